"""scripts/int8_cell_cache.py on a small GRU: the weights it packs step torch's int8 GRU cell (from a hidden in
[-1, 1] a GRU's output stays in it, and moves), and a frame is timed with the cache warm and flushed."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

import int8_cell_cache  # noqa: E402


def test_a_small_gru_is_timed_cached_and_flushed() -> None:
    layers = int8_cell_cache.cell_weights(32, 24, np.random.default_rng(0))
    noise = torch.Generator().manual_seed(0)
    x, h = torch.randn(1, 24, generator=noise), torch.tanh(torch.randn(1, 32, generator=noise))  # a GRU's hidden
    out = torch.ops.quantized.quantized_gru_cell_dynamic(x, h, *layers[0])
    assert out.shape == (1, 32) and torch.all(out.abs() <= 1.0 + 1e-6) and not torch.allclose(out, h)
    flush = np.ones(1000)
    assert int8_cell_cache.frame_ms(layers, x, h, None) > 0.0
    assert int8_cell_cache.frame_ms(layers, x, h, flush) > 0.0
