"""The live int8 step: the numpy step (model/inference/numpy_step.py) with the generator's GRU cells and output Linear
run by torch's dynamic int8 kernels, the only part of a frame that int8 makes cheaper.

Those products read most of a frame's bytes (a paper-size generator's weights, int8 a quarter of fp32:
model/inference/int8.py). Everything else of the step (the speech encoder's convolutions, FiLM, the element-wise
gate math) stays numpy's, which costs less per call than torch's per-op dispatch, and the state is the numpy
step's (numpy arrays), so batching, holds and restarts work on it as on the fp32 default. The quantised modules are
made from the numpy step's own weights: no torch GestureModel is built for a stream.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import torch

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.core.threads import threads_for_torch
from gesturecast.model.inference.numpy_step import NumpyStepModel
from gesturecast.model.nets.states import GeneratorState, GestureState


def _packed(weight: np.ndarray, bias: np.ndarray, observer: Any) -> torch.ScriptObject:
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


class Int8StepModel:
    """A StepBackend on numpy arrays: `fp32`'s init_state, restyle and speech encoder, and a generator step whose
    GRU cells and output Linear run in int8."""

    def __init__(self, fp32: NumpyStepModel) -> None:
        try:
            from torch.ao.quantization import default_dynamic_qconfig
        except ImportError:
            raise GesturecastError(
                f"int8 needs torch.ao.quantization, which torch {torch.__version__} does not have: use --precision fp32"
            ) from None
        threads_for_torch()
        observer = default_dynamic_qconfig.weight
        self.fp32 = fp32
        self.cells = [
            (
                _packed(w_ih_t.T, b_ih, observer()),
                _packed(w_hh_t.T, b_hh, observer()),
                torch.from_numpy(b_ih),
                torch.from_numpy(b_hh),
            )
            for w_ih_t, w_hh_t, b_ih, b_hh in fp32.cells
        ]
        self.out = _packed(fp32.pose_out[0].T, fp32.pose_out[1], observer())

    def init_state(self, batch: int, style_embedding: np.ndarray, y0: np.ndarray) -> GestureState:
        """NumpyStepModel.init_state."""
        return self.fp32.init_state(batch, style_embedding, y0)

    def restyle(self, state: GestureState, style_embedding: np.ndarray) -> GestureState:
        """NumpyStepModel.restyle."""
        return self.fp32.restyle(state, style_embedding)

    def speech_step(self, frame: np.ndarray, state: GestureState) -> np.ndarray:
        """NumpyStepModel.speech_step (fp32)."""
        return self.fp32.speech_step(frame, state)

    def generator_step(self, speech: np.ndarray, state: GeneratorState) -> np.ndarray:
        """NumpyStepModel.generator_step with int8 GRU cells and output Linear: y_t (B, D); new hiddens and y_t go
        into `state`."""
        gamma, beta, hidden = state.gamma, state.beta, state.hidden
        x = np.concatenate([speech, state.prev], axis=-1)
        new_hidden = np.empty_like(hidden)
        with torch.no_grad():
            for layer, (weight_ih, weight_hh, bias_ih, bias_hh) in enumerate(self.cells):
                new_hidden[layer] = torch.ops.quantized.quantized_gru_cell_dynamic(
                    torch.from_numpy(x), torch.from_numpy(hidden[layer]), weight_ih, weight_hh, bias_ih, bias_hh
                ).numpy()
                x = (1.0 + gamma[layer]) * new_hidden[layer] + beta[layer]
            y = torch.ops.quantized.linear_dynamic(torch.from_numpy(x), self.out, reduce_range=True).numpy()
        state.hidden, state.prev = new_hidden, y
        return y

    def step(self, audio_frame: np.ndarray, state: GestureState) -> tuple[np.ndarray, GestureState]:
        """One audio feature frame (B, in_dim) -> pose features y_t (B, D), as GestureModel.step in int8."""
        speech = self.speech_step(np.asarray(audio_frame, dtype=np.float32), state)
        return self.generator_step(speech, state.generator), state
