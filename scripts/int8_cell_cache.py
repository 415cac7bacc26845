"""What the paper-size generator's two int8 GRU cells cost per frame with their weights in the cache and after the
last-level cache was flushed between frames (by reading a 40 MB array): as `Int8StepModel` runs them (onnxruntime's
int8 products, the gates in numpy) and as torch's dynamic int8 GRU cell kernel runs them. The gap between cached
and flushed is how much of a live int8 frame is the memory traffic of the cells rather than their arithmetic.

    taskset -c 0 python scripts/int8_cell_cache.py
"""

from __future__ import annotations

import argparse
import time
import warnings
from collections.abc import Callable

import numpy as np
import torch

from gesturecast.model.inference.int8_step import Int8Products, quantize_weight
from gesturecast.model.inference.numpy_step import gru_cell
from gesturecast.model.nets.config import load_config

#: Bytes read between frames to flush the last-level cache (larger than any L3 of these machines).
FLUSH_BYTES = 40_000_000

#: One frame of the two cells from x (1, inputs) and h (1, hidden).
Frame = Callable[[np.ndarray, np.ndarray], None]

Weights = list[tuple[np.ndarray, np.ndarray, np.ndarray]]


def cell_weights(hidden: int, inputs: int, rng: np.random.Generator) -> Weights:
    """Random weights of a two-layer GRU, transposed as the numpy step keeps them (w_ih_t (in, 3H), w_hh_t (H, 3H)),
    with a zero bias (3H,): layer 1 reads `inputs` values, layer 2 the first's hidden."""
    return [
        (
            rng.normal(0.0, 0.05, (width, 3 * hidden)).astype(np.float32),
            rng.normal(0.0, 0.05, (hidden, 3 * hidden)).astype(np.float32),
            np.zeros(3 * hidden, np.float32),
        )
        for width in (inputs, hidden)
    ]


def onnxruntime_frame(weights: Weights) -> Frame:
    """The two cells as `Int8StepModel` steps them: one onnxruntime call per layer for both products."""
    layers = [Int8Products([(w_ih_t, bias), (w_hh_t, bias)]) for w_ih_t, w_hh_t, bias in weights]

    def frame(x: np.ndarray, h: np.ndarray) -> None:
        first = gru_cell(*layers[0](x, h), h)
        gru_cell(*layers[1](first, h), h)

    return frame


def _torch_pack(weight_t: np.ndarray, bias: np.ndarray) -> torch.ScriptObject:
    """A weight quantised as torch's dynamic quantisation does and packed for its int8 kernels."""
    quantized, scale = quantize_weight(weight_t)
    weight = torch.from_numpy(np.ascontiguousarray(quantized.T.astype(np.float32)) * float(scale))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", (DeprecationWarning, UserWarning))
        packed = torch.quantize_per_tensor(weight, float(scale), 0, torch.qint8)
    return torch.ops.quantized.linear_prepack(packed, torch.from_numpy(bias))


def torch_frame(weights: Weights) -> Frame:
    """The two cells by torch's dynamic int8 GRU cell kernel."""
    layers = [
        (_torch_pack(w_ih_t, bias), _torch_pack(w_hh_t, bias), torch.from_numpy(bias), torch.from_numpy(bias))
        for w_ih_t, w_hh_t, bias in weights
    ]

    def frame(x: np.ndarray, h: np.ndarray) -> None:
        hidden = torch.from_numpy(h)
        with torch.no_grad():
            first = torch.ops.quantized.quantized_gru_cell_dynamic(torch.from_numpy(x), hidden, *layers[0])
            torch.ops.quantized.quantized_gru_cell_dynamic(first, hidden, *layers[1])

    return frame


def frame_ms(frame: Frame, x: np.ndarray, h: np.ndarray, flush: np.ndarray | None) -> float:
    """One frame's two cells (ms), after reading `flush` when given."""
    if flush is not None:
        flush.sum()
    start = time.perf_counter()
    frame(x, h)
    return 1000.0 * (time.perf_counter() - start)


def main() -> None:
    """Print the median per-frame cost of the cells, cached and flushed, for both kernels, alternating in rounds."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default="paper", help="model config whose generator size is measured")
    parser.add_argument("--inputs", type=int, default=400, help="layer 1 input width (speech, pose, choice)")
    parser.add_argument("--frames", type=int, default=300, help="frames per round")
    args = parser.parse_args()
    torch.set_num_threads(1)
    hidden = load_config(args.config).generator.gru_size
    rng = np.random.default_rng(0)
    weights = cell_weights(hidden, args.inputs, rng)
    frames = {"onnxruntime": onnxruntime_frame(weights), "torch": torch_frame(weights)}
    x = rng.standard_normal((1, args.inputs)).astype(np.float32)
    h = np.tanh(rng.standard_normal((1, hidden))).astype(np.float32)
    flush = np.ones(FLUSH_BYTES // 8)
    results: dict[tuple[str, str], list[float]] = {}
    for _ in range(2):
        for kernel, frame in frames.items():
            for name, touch in (("cached", None), ("flushed", flush)):
                results.setdefault((kernel, name), []).extend(frame_ms(frame, x, h, touch) for _ in range(args.frames))
    for kernel in frames:
        cached, flushed = (float(np.median(results[kernel, name])) for name in ("cached", "flushed"))
        print(
            f"two int8 GRU cells of {hidden}, one thread, {kernel}: {cached:.3f} ms a frame cached, "
            f"{flushed:.3f} ms flushed"
        )


if __name__ == "__main__":
    main()
