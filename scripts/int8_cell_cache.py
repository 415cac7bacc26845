"""What the paper-size generator's two int8 GRU cells cost per frame with their weights in the cache and after the
last-level cache was flushed between frames (by reading a 40 MB array), as `Int8StepModel` runs them. The gap is
how much of a live int8 frame is the memory traffic of the cells rather than their arithmetic.

    taskset -c 0 python scripts/int8_cell_cache.py
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from torch.ao.quantization import default_dynamic_qconfig

from gesturecast.model.inference.int8_step import pack_int8
from gesturecast.model.nets.config import load_config

#: Bytes read between frames to flush the last-level cache (larger than any L3 of these machines).
FLUSH_BYTES = 40_000_000


def cell_weights(hidden: int, inputs: int, rng: np.random.Generator) -> list[tuple[torch.ScriptObject, ...]]:
    """Random packed int8 weights of a two-layer GRU (layer 1 reads `inputs` values, layer 2 the first's hidden)."""
    layers = []
    bias = torch.zeros(3 * hidden)
    for width in (inputs, hidden):
        w_ih = rng.normal(0.0, 0.05, (3 * hidden, width)).astype(np.float32)
        w_hh = rng.normal(0.0, 0.05, (3 * hidden, hidden)).astype(np.float32)
        packed = [pack_int8(w, bias.numpy(), default_dynamic_qconfig.weight()) for w in (w_ih, w_hh)]
        layers.append((*packed, bias, bias))
    return layers


def frame_ms(
    layers: list[tuple[torch.ScriptObject, ...]], x: torch.Tensor, h: torch.Tensor, flush: np.ndarray | None
) -> float:
    """One frame's two cells (ms), after reading `flush` when given."""
    if flush is not None:
        flush.sum()
    start = time.perf_counter()
    with torch.no_grad():
        first = torch.ops.quantized.quantized_gru_cell_dynamic(x, h, *layers[0])
        torch.ops.quantized.quantized_gru_cell_dynamic(first, h, *layers[1])
    return 1000.0 * (time.perf_counter() - start)


def main() -> None:
    """Print the median per-frame cost of the cells, cached and flushed, alternating in rounds."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default="paper", help="model config whose generator size is measured")
    parser.add_argument("--inputs", type=int, default=400, help="layer 1 input width (speech, pose, choice)")
    parser.add_argument("--frames", type=int, default=300, help="frames per round")
    args = parser.parse_args()
    torch.set_num_threads(1)
    hidden = load_config(args.config).generator.gru_size
    rng = np.random.default_rng(0)
    layers = cell_weights(hidden, args.inputs, rng)
    x, h = torch.randn(1, args.inputs), torch.randn(1, hidden)
    flush = np.ones(FLUSH_BYTES // 8)
    results: dict[str, list[float]] = {"cached": [], "flushed": []}
    for _ in range(2):
        for name, touch in (("cached", None), ("flushed", flush)):
            results[name] += [frame_ms(layers, x, h, touch) for _ in range(args.frames)]
    cached, flushed = (float(np.median(results[name])) for name in ("cached", "flushed"))
    print(f"two int8 GRU cells of {hidden}, one thread: {cached:.3f} ms a frame cached, {flushed:.3f} ms flushed")


if __name__ == "__main__":
    main()
