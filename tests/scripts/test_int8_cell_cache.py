"""scripts/int8_cell_cache.py on a small GRU: both kernels' frames run on its weights (torch's cell, given the same
weights, steps a hidden in [-1, 1] to one in it that moved), and a frame is timed with the cache warm and flushed."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

import int8_cell_cache  # noqa: E402


def test_a_small_gru_is_timed_cached_and_flushed() -> None:
    rng = np.random.default_rng(0)
    weights = int8_cell_cache.cell_weights(32, 24, rng)
    assert [w.shape for w in weights[0]] == [(24, 96), (32, 96), (96,)]
    x, h = rng.standard_normal((1, 24)).astype(np.float32), np.tanh(rng.standard_normal((1, 32))).astype(np.float32)
    packed = int8_cell_cache._torch_pack(weights[0][0], weights[0][2])
    out = torch.ops.quantized.quantized_gru_cell_dynamic(
        torch.from_numpy(x),
        torch.from_numpy(h),
        packed,
        int8_cell_cache._torch_pack(weights[0][1], weights[0][2]),
        torch.from_numpy(weights[0][2]),
        torch.from_numpy(weights[0][2]),
    )
    assert out.shape == (1, 32) and torch.all(out.abs() <= 1.0 + 1e-6) and not torch.allclose(out, torch.from_numpy(h))
    flush = np.ones(1000)
    for frame in (int8_cell_cache.onnxruntime_frame(weights), int8_cell_cache.torch_frame(weights)):
        assert int8_cell_cache.frame_ms(frame, x, h, None) > 0.0
        assert int8_cell_cache.frame_ms(frame, x, h, flush) > 0.0
