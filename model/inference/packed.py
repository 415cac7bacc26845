"""fp32 torch inference: the generator's GRU cells and output Linear repacked with pre-transposed weights, and the
frame step in the fewest torch calls (`PackedStep`, what the torch fp32 step backend runs).

At batch 1 a generator step is a handful of matrix-vector products that read every weight once (≈42 MB at the paper
size, docs/design.md, "Performance"). torch's GRUCell and Linear multiply by W^T of a row-major (out, in) weight;
stored as a contiguous (in, out) matrix instead, the same product runs faster, most of all inside a frame, where the
rest of the frame's work has pushed the weights out of the cache (docs/performance.md has the figures); torch's fused
GRU cell function takes the transposes' views, so a cell is still one call. At the default size torch's per-call
overhead is the rest of the cost, so the step skips the modules' calls. The math is GestureModel.step's, gate for
gate, so results agree with the original to float32 rounding (checked by tests/model/inference/test_packed.py).
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from gesturecast.model.nets.networks import GestureModel
from gesturecast.model.nets.states import GeneratorState, GestureState


class PackedGRUCell(nn.Module):
    """Inference twin of an nn.GRUCell with both weights stored transposed (contiguous (in, 3H) matrices):
    forward(x (B, in), h (B, H)) -> h' (B, H), torch's fused cell function given the transposes' views."""

    def __init__(self, cell: nn.GRUCell) -> None:
        super().__init__()
        self.hidden_size = cell.hidden_size
        self.register_buffer("weight_ih_t", cell.weight_ih.detach().t().contiguous())
        self.register_buffer("weight_hh_t", cell.weight_hh.detach().t().contiguous())
        self.register_buffer("bias_ih", cell.bias_ih.detach().clone())
        self.register_buffer("bias_hh", cell.bias_hh.detach().clone())

    def weights(self) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """(W_ih, W_hh, b_ih, b_hh) as torch.gru_cell takes them, the weights as views of the stored transposes (so
        its products multiply by a contiguous (in, out) matrix)."""
        return self.weight_ih_t.t(), self.weight_hh_t.t(), self.bias_ih, self.bias_hh

    def forward(self, x: Tensor, h: Tensor) -> Tensor:
        """h' = (1 - z) n + z h, as torch.nn.GRUCell."""
        return torch.gru_cell(x, h, *self.weights())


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
    """An eval-mode copy of `model` whose generator GRU cells and output Linear are packed (the original is
    untouched; already quantised or packed modules are kept as they are)."""
    packed = copy.deepcopy(model).eval()
    generator = packed.generator
    generator.cells = nn.ModuleList(PackedGRUCell(c) if type(c) is nn.GRUCell else c for c in generator.cells)
    if type(generator.out) is nn.Linear:
        generator.out = PackedLinear(generator.out)
    return packed


def _cell_function(cell: PackedGRUCell) -> Callable[[Tensor, Tensor], Tensor]:
    """`cell` as a function of (x, h): torch's fused cell function on its weights, without the module's call."""
    weights = cell.weights()
    return lambda x, h: torch.gru_cell(x, h, *weights)


def _transposed(linear: nn.Linear | nn.Conv1d | PackedLinear) -> tuple[Tensor, Tensor]:
    """A Linear's (or a convolution's kernel's, flattened channel-major) weight as a contiguous (in, out) matrix,
    and its bias."""
    if isinstance(linear, PackedLinear):
        return linear.weight_t, linear.bias
    return linear.weight.detach().reshape(linear.weight.shape[0], -1).t().contiguous(), linear.bias.detach()


class PackedStep:
    """`GestureModel.step` of an fp32 model in eval mode in the fewest torch calls: the causal convolutions' own ring
    windows, the Linears' weights as (in, out) matrices, the GRU cells packed and each one fused call, FiLM as one
    fused multiply-add. At the default size a step's cost is torch's per-call overhead, which the modules' own calls
    raise by a third; the same state and math as `model.step`, so the two agree to float32 rounding."""

    def __init__(self, model: GestureModel) -> None:
        encoder, generator = model.speech_encoder, model.generator
        self._convs = [(conv, *_transposed(conv.conv)) for conv in (encoder.conv_1, encoder.conv_2)]
        self._speech_out = _transposed(encoder.out)
        self._cells = [_cell_function(c if type(c) is PackedGRUCell else PackedGRUCell(c)) for c in generator.cells]
        self._pose_out = _transposed(generator.out)
        self._generator = generator
        # one product for every layer's FiLM, its columns ordered (gamma or beta, layer, H)
        films = [_transposed(film) for film in generator.film]
        weight = torch.stack([w for w, _ in films], dim=1).unflatten(2, (2, -1)).transpose(1, 2).flatten(1)
        bias = torch.stack([b for _, b in films]).unflatten(1, (2, -1)).transpose(0, 1).flatten()
        self._film = (weight.contiguous(), bias.contiguous())

    @staticmethod
    def packable(model: GestureModel) -> bool:
        """Whether `model`'s step layers are fp32 torch modules or packed ones (not int8 ones)."""
        generator, encoder = model.generator, model.speech_encoder
        return (
            all(type(c) in (nn.GRUCell, PackedGRUCell) for c in generator.cells)
            and type(generator.out) in (nn.Linear, PackedLinear)
            and type(encoder.out) is nn.Linear
        )

    def restyle(self, state: GeneratorState, style: Tensor) -> None:
        """GestureGenerator.restyle: the FiLM of another style or condition (B, ·) or (·,) into `state`, every layer's
        from one product."""
        batch, layers = state.prev.shape[0], len(self._cells)
        films = torch.addmm(self._film[1], self._generator.batch_condition(style, batch), self._film[0])
        films = films.view(batch, 2 * layers, -1).transpose(0, 1)  # (gammas then betas, B, H)
        state.gamma, state.beta = films[:layers], films[layers:]

    def speech(self, frame: Tensor, state: GestureState) -> Tensor:
        """SpeechEncoder.step: one audio feature frame (B, in_dim) -> its speech embedding (B, out_dim)."""
        hidden = frame
        for (conv, weight, bias), conv_state in zip(self._convs, (state.speech.conv_1, state.speech.conv_2)):
            hidden = F.elu(torch.addmm(bias, conv.window(hidden, conv_state), weight))
        return torch.addmm(self._speech_out[1], hidden, self._speech_out[0])

    def generator(self, speech: Tensor, state: GeneratorState) -> Tensor:
        """GestureGenerator.step: a speech embedding (B, S) -> y_t (B, D); the new hiddens and y_t go into `state`."""
        x = torch.cat([speech, state.prev], dim=-1)
        hiddens = []
        for cell, h, gamma, beta in zip(self._cells, state.hidden, state.gamma, state.beta):
            h = cell(x, h)
            hiddens.append(h)
            x = torch.addcmul(h + beta, h, gamma)  # (1 + gamma) h + beta
        y = torch.addmm(self._pose_out[1], x, self._pose_out[0])
        state.hidden, state.prev = torch.stack(hiddens), y
        return y

    def __call__(self, frame: Tensor, state: GestureState) -> Tensor:
        """One audio feature frame (B, in_dim) -> y_t (B, D), advancing `state` as GestureModel.step does."""
        return self.generator(self.speech(frame, state), state.generator)
