"""fp32 torch inference with pre-transposed weights: the generator's GRU cells and output Linear repacked.

At batch 1 a generator step is a handful of matrix-vector products over ≈42 MB of weights (paper size,
docs/design.md, "Performance"). torch's GRUCell and Linear multiply by W^T of a row-major (out, in) weight; stored as
a contiguous (in, out) matrix instead, the same product runs faster (`gesturecast bench` measures both;
docs/performance.md has the figures). The math is GRUCell's, gate for gate, so results agree with the original to
float32 rounding (checked by tests/model/inference/test_packed.py).
"""

from __future__ import annotations

import copy

import torch
from torch import Tensor, nn

from gesturecast.model.nets.networks import GestureModel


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
