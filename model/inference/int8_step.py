"""The live int8 step: the numpy step (model/inference/numpy_step.py) with the generator's GRU cells and output Linear
run by torch's dynamic int8 kernels, the only part of a frame that int8 makes cheaper.

Those products read most of a frame's bytes (a paper-size generator's weights, int8 a quarter of fp32:
model/inference/int8.py). Everything else of the step (the speech encoder's convolutions, FiLM, the element-wise
gate math) stays numpy's, which costs less per call than torch's per-op dispatch, and the state is the numpy
step's (numpy arrays), so batching, holds and restarts work on it as on the fp32 default. The int8 weights are
quantised and packed from the numpy step's own arrays: no torch GestureModel is built for a stream.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import torch

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.core.threads import threads_for_torch
from gesturecast.model.inference.numpy_step import NumpyStepModel


def pack_int8(weight: np.ndarray, bias: np.ndarray, observer: Any) -> torch.ScriptObject:
    """A weight (out, in) and bias quantised as `quantize_model` quantises them (`observer`: torch's default dynamic
    weight observer, per tensor, symmetric, int8) and packed for torch's dynamic int8 kernels."""
    weight_t = torch.from_numpy(np.ascontiguousarray(weight))
    observer(weight_t)
    scale, zero_point = observer.calculate_qparams()
    with warnings.catch_warnings():
        # torch marks its quantised tensors deprecated (in favour of torchao) but still ships the kernels.
        warnings.simplefilter("ignore", (DeprecationWarning, UserWarning))
        quantized = torch.quantize_per_tensor(weight_t, float(scale), int(zero_point), torch.qint8)
    return torch.ops.quantized.linear_prepack(quantized, torch.from_numpy(np.ascontiguousarray(bias)))


class Int8StepModel(NumpyStepModel):
    """A StepBackend on numpy arrays: the numpy step of `fp32` (its weights, init_state, restyle, speech encoder and
    FiLM), with the generator's GRU cells and output Linear run in int8."""

    def __init__(self, fp32: NumpyStepModel) -> None:
        try:
            from torch.ao.quantization import default_dynamic_qconfig
        except ImportError:
            raise GesturecastError(
                f"int8 needs torch.ao.quantization, which torch {torch.__version__} does not have: use --precision fp32"
            ) from None
        threads_for_torch()
        self.__dict__.update(vars(fp32))  # the same arrays, not copies: built once from the checkpoint
        observer = default_dynamic_qconfig.weight
        self.int8_cells = [
            (
                pack_int8(w_ih_t.T, b_ih, observer()),
                pack_int8(w_hh_t.T, b_hh, observer()),
                torch.from_numpy(b_ih),
                torch.from_numpy(b_hh),
            )
            for w_ih_t, w_hh_t, b_ih, b_hh in fp32.cells
        ]
        self.int8_out = pack_int8(fp32.pose_out[0].T, fp32.pose_out[1], observer())

    def cell(self, layer: int, x: np.ndarray, h: np.ndarray) -> np.ndarray:
        """The GRU update of generator layer `layer` by torch's dynamic int8 GRU cell kernel."""
        with torch.no_grad():
            return torch.ops.quantized.quantized_gru_cell_dynamic(
                torch.from_numpy(x), torch.from_numpy(h), *self.int8_cells[layer]
            ).numpy()

    def output(self, x: np.ndarray) -> np.ndarray:
        """The generator's output Linear by torch's dynamic int8 Linear kernel."""
        with torch.no_grad():
            return torch.ops.quantized.linear_dynamic(torch.from_numpy(x), self.int8_out, reduce_range=True).numpy()
