"""fp32 inference with pre-transposed weights: the generator's GRU cells and output Linear repacked for
torch, and the whole frame step (speech encoder + generator) in numpy on the same weights.

At batch 1 a generator step is a handful of matrix-vector products over ≈42 MB of weights (paper
size, docs/design.md, "Performance"). torch's GRUCell and Linear multiply by W^T of a row-major (out, in)
weight; stored as a contiguous (in, out) matrix instead, the same product runs faster (`gesturecast bench`
measures both; docs/performance.md has the figures). The math is GRUCell's, gate for gate, so results agree with the
original to float32 rounding (checked by tests/model/inference/test_numpy_step.py).

`NumpyStepModel` runs the frame step of `GestureModel.step` in numpy, sharing the packed weights: on
the AMD CPUs measured, numpy's OpenBLAS multiplies a vector by a (in, out) matrix faster than torch's MKL,
and numpy's element-wise calls cost less than torch's per-op dispatch, so the default model's step at
batch 1 is faster than torch's (`gesturecast bench`, variant "numpy"; docs/performance.md). Its
state is the torch model's GestureState (tensors sharing memory with the arrays it updates), so
everything that batches, holds or drops state rows works on it unchanged.
"""

from __future__ import annotations

import copy

import numpy as np
import torch
from torch import Tensor, nn

from gesturecast.model.nets.networks import CausalConv1d, ConvState, GeneratorState, GestureModel, GestureState


class PackedGRUCell(nn.Module):
    """Inference twin of an nn.GRUCell: r, z, n gates from x @ W_ih^T and h @ W_hh^T with both
    transposes stored contiguously; forward(x (B, in), h (B, H)) -> h' (B, H)."""

    def __init__(self, cell: nn.GRUCell) -> None:
        super().__init__()
        self.hidden_size = cell.hidden_size
        self.register_buffer("weight_ih_t", cell.weight_ih.detach().t().contiguous())
        self.register_buffer("weight_hh_t", cell.weight_hh.detach().t().contiguous())
        self.register_buffer("bias_ih", cell.bias_ih.detach().clone())
        self.register_buffer("bias_hh", cell.bias_hh.detach().clone())

    def forward(self, x: Tensor, h: Tensor) -> Tensor:
        """h' = (1 - z) n + z h, as torch.nn.GRUCell."""
        input_r, input_z, input_n = torch.addmm(self.bias_ih, x, self.weight_ih_t).chunk(3, dim=1)
        hidden_r, hidden_z, hidden_n = torch.addmm(self.bias_hh, h, self.weight_hh_t).chunk(3, dim=1)
        reset = torch.sigmoid(input_r + hidden_r)
        update = torch.sigmoid(input_z + hidden_z)
        new = torch.tanh(input_n + reset * hidden_n)
        return new + update * (h - new)


class PackedLinear(nn.Module):
    """Inference twin of an nn.Linear with its weight stored transposed: forward(x (B, in)) -> (B, out)."""

    def __init__(self, linear: nn.Linear) -> None:
        super().__init__()
        self.register_buffer("weight_t", linear.weight.detach().t().contiguous())
        self.register_buffer("bias", linear.bias.detach().clone())

    def forward(self, x: Tensor) -> Tensor:
        """x W^T + b."""
        return torch.addmm(self.bias, x, self.weight_t)


def pack_model(model: GestureModel) -> GestureModel:
    """An eval-mode copy of `model` whose generator GRU cells and output Linear are packed (the
    original is untouched; already quantised or packed modules are kept as they are)."""
    packed = copy.deepcopy(model).eval()
    generator = packed.generator
    generator.cells = nn.ModuleList(PackedGRUCell(c) if type(c) is nn.GRUCell else c for c in generator.cells)
    if type(generator.out) is nn.Linear:
        generator.out = PackedLinear(generator.out)
    return packed


def _array(tensor: Tensor) -> np.ndarray:
    """A contiguous float32 numpy view of a tensor (a copy only when it is not contiguous float32 already)."""
    return np.ascontiguousarray(tensor.detach().numpy(), dtype=np.float32)


# numpy's OpenBLAS multiplies a few rows by a large matrix through its general product, which first copies the
# whole matrix, so two rows cost several times two matrix-vector products (docs/performance.md has the timings):
# from 2^19 weights and up to 8 rows the row products win, below 2^19 the general product does.
ROWWISE_MIN_WEIGHTS = 1 << 19
ROWWISE_MAX_ROWS = 8


def product(x: np.ndarray, weight_t: np.ndarray) -> np.ndarray:
    """x (B, in) @ weight_t (in, out), as one matrix-vector product per row where that is faster (see above)."""
    rows = x.shape[0]
    if rows == 1 or rows > ROWWISE_MAX_ROWS or weight_t.size < ROWWISE_MIN_WEIGHTS:
        return x @ weight_t
    out = np.empty((rows, weight_t.shape[1]), dtype=np.result_type(x, weight_t))
    for row in range(rows):
        np.matmul(x[row], weight_t, out=out[row])
    return out


def _elu(x: np.ndarray) -> np.ndarray:
    """F.elu with alpha 1."""
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0)))


def _sigmoid(x: np.ndarray) -> np.ndarray:
    """The logistic function, as tanh (one transcendental call, no overflow for large |x|)."""
    return 0.5 + 0.5 * np.tanh(0.5 * x)


class NumpyConv:
    """CausalConv1d.step in numpy: the same mirrored ring buffer (ConvState, updated in place), one product."""

    def __init__(self, conv: CausalConv1d) -> None:
        self.kernel_size = conv.kernel_size
        self.weight_t = _array(conv.conv.weight.reshape(conv.conv.out_channels, -1).t())
        self.bias = _array(conv.conv.bias)

    def step(self, x: np.ndarray, state: ConvState) -> np.ndarray:
        """(B, C_in) -> (B, C_out), advancing the ring."""
        k, p, ring = self.kernel_size, state.pos, state.buffer.numpy()
        ring[:, :, p] = x
        ring[:, :, p + k] = x
        state.pos = (p + 1) % k
        return product(ring[:, :, p + 1 : p + 1 + k].reshape(x.shape[0], -1), self.weight_t) + self.bias


class NumpyStepModel:
    """GestureModel.step, init_state and restyle of a packed model, the step in numpy (see the module doc).

    init_state and restyle (FiLM, once per style) are the torch model's; step takes and returns tensors."""

    def __init__(self, packed: GestureModel) -> None:
        encoder, generator = packed.speech_encoder, packed.generator
        packed_cells = all(isinstance(c, PackedGRUCell) for c in generator.cells)
        if not packed_cells or not isinstance(generator.out, PackedLinear):
            raise TypeError("NumpyStepModel needs the fp32 packed model of pack_model")
        self.torch_model = packed
        self.convs = (NumpyConv(encoder.conv_1), NumpyConv(encoder.conv_2))
        self.speech_out = (_array(encoder.out.weight.t()), _array(encoder.out.bias))
        self.cells = [
            (c.weight_ih_t.numpy(), c.weight_hh_t.numpy(), c.bias_ih.numpy(), c.bias_hh.numpy())
            for c in generator.cells
        ]
        self.pose_out = (generator.out.weight_t.numpy(), generator.out.bias.numpy())

    def init_state(self, batch: int, style_embedding: Tensor, y0: Tensor) -> GestureState:
        """As GestureModel.init_state (its tensors are what `step` updates), without autograd history."""
        with torch.no_grad():
            return self.torch_model.init_state(batch, style_embedding, y0)

    def restyle(self, state: GestureState, style_embedding: Tensor) -> GestureState:
        """As GestureModel.restyle, without autograd history."""
        with torch.no_grad():
            return self.torch_model.restyle(state, style_embedding)

    def speech_step(self, frame: np.ndarray, state: GestureState) -> np.ndarray:
        """SpeechEncoder.step: audio features (B, in_dim) -> speech embedding (B, out_dim)."""
        hidden = _elu(self.convs[0].step(frame, state.speech.conv_1))
        hidden = _elu(self.convs[1].step(hidden, state.speech.conv_2))
        return product(hidden, self.speech_out[0]) + self.speech_out[1]

    def generator_step(self, speech: np.ndarray, state: GeneratorState) -> np.ndarray:
        """GestureGenerator.step: speech embedding (B, S) -> y_t (B, D); new hiddens and y_t go into `state`."""
        gamma, beta = state.gamma.numpy(), state.beta.numpy()
        hidden = state.hidden.numpy()
        x = np.concatenate([speech, state.prev.numpy()], axis=-1)
        new_hidden = np.empty_like(hidden)
        for layer, (weight_ih_t, weight_hh_t, bias_ih, bias_hh) in enumerate(self.cells):
            h = hidden[layer]
            size = h.shape[-1]
            gates_x, gates_h = product(x, weight_ih_t) + bias_ih, product(h, weight_hh_t) + bias_hh
            reset_update = _sigmoid(gates_x[:, : 2 * size] + gates_h[:, : 2 * size])
            new = np.tanh(gates_x[:, 2 * size :] + reset_update[:, :size] * gates_h[:, 2 * size :])
            new_hidden[layer] = new + reset_update[:, size:] * (h - new)
            x = (1.0 + gamma[layer]) * new_hidden[layer] + beta[layer]
        y = product(x, self.pose_out[0]) + self.pose_out[1]
        state.hidden, state.prev = torch.from_numpy(new_hidden), torch.from_numpy(y)
        return y

    def step(self, audio_frame: Tensor, state: GestureState) -> tuple[Tensor, GestureState]:
        """One audio feature frame (B, 81) -> pose features y_t (B, D), as GestureModel.step."""
        speech = self.speech_step(_array(audio_frame), state)
        return torch.from_numpy(self.generator_step(speech, state.generator)), state
