"""The live int8 step: the numpy step (model/inference/numpy_step.py) with the generator's GRU cells' and output
Linear's products run by onnxruntime's dynamic int8 kernels, the only part of a frame that int8 makes cheaper.

Those products read most of a frame's bytes (a paper-size generator's weights, int8 a quarter of fp32:
model/inference/int8.py). Each weight is quantised per tensor, symmetric, as torch's dynamic quantisation does
(`quantize_weight`); the activations are quantised per call to uint8 over their own range (onnxruntime's
DynamicQuantizeMatMul; torch's kernels use 7 of the 8 bits on x86). The weights are handed to onnxruntime as uint8
with zero point 128 (the same values): its AVX2 kernel for uint8 activations by int8 weights sums pairs of products
in 16 bits, which saturates on weights spread evenly up to the scale's ends (a freshly initialised network's).
Everything else of the step (the speech encoder's convolutions, FiLM, the gate arithmetic) stays numpy's, the state
is the numpy step's, and neither torch nor the `onnx` package is imported: model/inference/onnx_proto.py writes the
graphs.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.inference.numpy_step import NumpyStepModel, gru_cell
from gesturecast.model.inference.onnx_proto import Node, Value, model_bytes

#: int8 levels on either side of zero a weight's largest magnitude maps to (torch's symmetric qint8 observer).
HALF_RANGE = 127.5
#: The zero point of the uint8 form of the int8 weights onnxruntime is given (module docstring).
ZERO_POINT = 128
#: The operator set versions the int8 graphs import (DynamicQuantizeMatMul is in Microsoft's contrib domain).
OPSETS = {"": 17, "com.microsoft": 1}


def quantize_weight(weight: np.ndarray) -> tuple[np.ndarray, np.float32]:
    """A weight as int8 values and one scale (w ≈ q * scale): scale = max|w| / 127.5, q = w times the float32
    reciprocal of the scale, rounded half to even and clipped to [-128, 127], as torch's default dynamic weight
    observer and quantize_per_tensor give."""
    scale = np.float32(max(float(np.abs(weight).max()), float(np.finfo(np.float32).eps)) / HALF_RANGE)
    scaled = np.asarray(weight, np.float32) * (np.float32(1.0) / scale)
    return np.clip(np.rint(scaled), -128, 127).astype(np.int8), scale


class Int8Products:
    """x_k (B, in_k) @ W_k + b_k for a few weights at once (one onnxruntime session, one call), each W_k (in_k, out_k)
    quantised by `quantize_weight` and the x_k quantised per call to uint8; `threads` intra-op threads."""

    def __init__(self, weights: Sequence[tuple[np.ndarray, np.ndarray]], threads: int = 1) -> None:
        try:
            import onnxruntime
        except ImportError:
            raise GesturecastError("int8 needs onnxruntime: pip install onnxruntime, or use --precision fp32") from None
        nodes, initializers, inputs, outputs = [], {}, [], []
        for k, (weight_t, bias) in enumerate(weights):
            quantized, scale = quantize_weight(weight_t)
            offset = (quantized.astype(np.int16) + ZERO_POINT).astype(np.uint8)
            initializers |= {f"w{k}": offset, f"s{k}": np.asarray(scale), f"z{k}": np.asarray(ZERO_POINT, np.uint8)}
            initializers[f"b{k}"] = np.asarray(bias, np.float32)
            nodes.append(
                Node("DynamicQuantizeMatMul", [f"x{k}", f"w{k}", f"s{k}", f"z{k}", f"b{k}"], [f"y{k}"], "com.microsoft")
            )
            inputs.append(Value(f"x{k}", np.float32, ["batch", weight_t.shape[0]]))
            outputs.append(Value(f"y{k}", np.float32, ["batch", weight_t.shape[1]]))
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads, options.inter_op_num_threads = threads, 1
        self._session = onnxruntime.InferenceSession(
            model_bytes(nodes, initializers, inputs, outputs, OPSETS), options, providers=["CPUExecutionProvider"]
        )
        self._names = [value.name for value in inputs]

    def __call__(self, *xs: np.ndarray) -> list[np.ndarray]:
        """The products of this call's inputs (float32, one per weight, in order)."""
        return self._session.run(None, {name: np.asarray(x, np.float32) for name, x in zip(self._names, xs)})


class Int8StepModel(NumpyStepModel):
    """A StepBackend on numpy arrays: the numpy step of `fp32` (its weights, init_state, restyle, speech encoder and
    FiLM), with the generator's GRU cells' and output Linear's products run in int8."""

    def __init__(self, fp32: NumpyStepModel, threads: int = 1) -> None:
        self.__dict__.update(vars(fp32))  # the same arrays, not copies: built once from the checkpoint
        self.int8_cells = [
            Int8Products([(w_ih_t, b_ih), (w_hh_t, b_hh)], threads) for w_ih_t, w_hh_t, b_ih, b_hh in fp32.cells
        ]
        self.int8_out = Int8Products([fp32.pose_out], threads)

    def cell(self, layer: int, x: np.ndarray, h: np.ndarray) -> np.ndarray:
        """The GRU update of generator layer `layer`, its two products in int8, the gates in numpy."""
        gates_x, gates_h = self.int8_cells[layer](x, h)
        return gru_cell(gates_x, gates_h, h)

    def output(self, x: np.ndarray) -> np.ndarray:
        """The generator's output Linear in int8."""
        return self.int8_out(x)[0]
