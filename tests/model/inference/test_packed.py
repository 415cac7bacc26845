"""The packed fp32 torch inference copy (pre-transposed generator weights) and its lean frame step against the
original networks."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from gesturecast.model.inference.int8 import is_quantized, quantize_model
from gesturecast.model.inference.packed import PackedGRUCell, PackedLinear, PackedStep, pack_model
from gesturecast.model.inference.torch_step import TorchStepBackend
from gesturecast.model.nets.config import load_config
from gesturecast.model.nets.networks import CausalConv1d, GestureModel

POSE_DIM = 48


@pytest.fixture(scope="module")
def model() -> GestureModel:
    torch.set_num_threads(1)
    torch.manual_seed(3)
    return GestureModel(load_config("default"), POSE_DIM).eval()


def test_packed_cell_is_the_gru_cell_math() -> None:
    torch.manual_seed(0)
    cell = nn.GRUCell(40, 32)
    x, h = torch.randn(5, 40), torch.randn(5, 32)
    torch.testing.assert_close(PackedGRUCell(cell)(x, h), cell(x, h), rtol=0, atol=2e-6)
    linear = nn.Linear(32, 7)
    torch.testing.assert_close(PackedLinear(linear)(h), linear(h), rtol=0, atol=2e-6)


def test_every_fp32_cell_and_the_output_layer_are_packed(model: GestureModel) -> None:
    for networks in (model, GestureModel(load_config("paper"), POSE_DIM)):
        packed = pack_model(networks)
        assert all(type(c) is PackedGRUCell for c in packed.generator.cells)
        assert type(packed.generator.out) is PackedLinear


def test_the_ring_window_is_what_the_convolution_multiplies() -> None:
    """CausalConv1d.window (what PackedStep multiplies by its own copy of the kernel) against the sequence forward."""
    torch.manual_seed(1)
    conv = CausalConv1d(5, 3, 4)
    frames = torch.randn(2, 5, 12)
    with torch.no_grad():
        offline = conv(frames)
        state = conv.init_state(2)
        weight = conv.conv.weight.reshape(3, -1)
        stepped = torch.stack([conv.window(frames[:, :, t], state) @ weight.t() + conv.conv.bias for t in range(12)], 2)
    torch.testing.assert_close(stepped, offline, rtol=0, atol=1e-5)


def test_packed_model_steps_like_the_original_over_300_frames(model: GestureModel) -> None:
    packed = pack_model(model)
    assert all(type(c) is PackedGRUCell for c in packed.generator.cells) and type(packed.generator.out) is PackedLinear
    assert all(type(c) is nn.GRUCell for c in model.generator.cells)  # the original is untouched
    frames = torch.randn(2, 300, model.speech_encoder.in_dim)
    style, y0 = torch.randn(2, model.cfg.style_encoder.latent_dim), torch.zeros(POSE_DIM)
    with torch.no_grad():
        reference = model.generate(frames, style, y0)
        state = packed.init_state(2, style, y0)
        stepped = torch.stack([packed.step(frames[:, t], state)[0] for t in range(300)], dim=1)
        offline = packed.generate(frames, style, y0)
    torch.testing.assert_close(stepped, offline, rtol=0, atol=1e-6)
    assert (stepped - reference).abs().max().item() < 1e-4  # autoregressive over 300 frames: float32 rounding only


@pytest.mark.parametrize("packed_first", [True, False], ids=["packed copy", "original modules"])
def test_lean_step_equals_the_model_step_over_300_frames_with_a_restyle(
    model: GestureModel, packed_first: bool
) -> None:
    """The torch backend's step and restyle (PackedStep) against GestureModel's on the same state, from the packed
    inference copy and from the original modules (which PackedStep packs itself)."""
    backend = TorchStepBackend(pack_model(model) if packed_first else model)
    assert backend.lean_step is not None
    rng = np.random.default_rng(4)
    cond = model.generator.cond_dim
    first, second = rng.standard_normal((2, 2, cond)).astype(np.float32)
    y0 = np.zeros(POSE_DIM, np.float32)
    lean, modules = backend.init_state(2, first, y0), backend.init_state(2, first, y0)
    worst = 0.0
    for t in range(300):
        if t == 150:
            backend.restyle(lean, second)
            with torch.no_grad():
                backend.model.restyle(modules, torch.from_numpy(second))
        frame = rng.standard_normal((2, model.speech_encoder.in_dim)).astype(np.float32)
        got, _ = backend.step(frame, lean)
        with torch.no_grad():
            want, _ = backend.model.step(torch.from_numpy(frame), modules)
        worst = max(worst, float(np.abs(got - want.numpy()).max()))
    assert worst < 1e-4  # autoregressive over 300 frames: float32 rounding only


def test_packing_a_quantized_model_keeps_its_int8_modules(model: GestureModel) -> None:
    packed = pack_model(quantize_model(model))
    assert is_quantized(packed.generator)
    assert not any(isinstance(m, (PackedGRUCell, PackedLinear)) for m in packed.modules())
    assert not PackedStep.packable(packed) and TorchStepBackend(packed).lean_step is None
