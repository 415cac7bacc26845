"""The causal networks: shapes, causality and receptive field, step == forward, parameter counts."""

from __future__ import annotations

import copy

import pytest
import torch

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.nets.config import load_config
from gesturecast.model.nets.networks import (
    CausalConv1d,
    GestureModel,
    SpeechEncoder,
    StyleEncoder,
    parameter_counts,
)

POSE_DIM = 27


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    """Small, deterministic CPU work: one intra-op thread and a fixed seed for every test."""
    torch.set_num_threads(1)
    torch.manual_seed(0)


@pytest.fixture(scope="module")
def small_model() -> GestureModel:
    """The small config's model in eval mode (dropout off) with its pose dimension."""
    torch.manual_seed(1)
    return GestureModel(load_config("small"), POSE_DIM).eval()


def _step_all(module, frames: torch.Tensor, state) -> torch.Tensor:
    """Run `module.step` over frames (B, T, F) and stack the outputs to (B, T, ...)."""
    return torch.stack([module.step(frames[:, t], state)[0] for t in range(frames.shape[1])], dim=1)


def test_causal_conv_step_matches_forward_and_reuses_its_buffer() -> None:
    conv = CausalConv1d(5, 7, 4).double()
    x = torch.randn(2, 5, 30, dtype=torch.float64)
    state = conv.init_state(2)
    buffer_ptr, buffer_shape = state.buffer.data_ptr(), state.buffer.shape
    stepped = torch.stack([conv.step(x[:, :, t], state)[0] for t in range(30)], dim=2)
    torch.testing.assert_close(stepped, conv(x))
    assert state.buffer.data_ptr() == buffer_ptr and state.buffer.shape == buffer_shape


def test_causal_conv_output_zero_padded_on_the_left_only() -> None:
    conv = CausalConv1d(1, 1, 3)
    with torch.no_grad():
        conv.conv.weight.copy_(torch.tensor([[[1.0, 10.0, 100.0]]]))
        conv.conv.bias.zero_()
    y = conv(torch.tensor([[[1.0, 2.0, 3.0]]]))
    torch.testing.assert_close(y, torch.tensor([[[100.0, 210.0, 321.0]]]))


def test_speech_encoder_shapes() -> None:
    encoder = SpeechEncoder(load_config("paper").speech_encoder).eval()
    assert encoder(torch.randn(3, 17, 81)).shape == (3, 17, 64)
    assert encoder.step(torch.randn(3, 81), encoder.init_state(3))[0].shape == (3, 64)


@pytest.mark.parametrize("t", [10, 32, 50])
def test_speech_encoder_receptive_field_is_33_causal_frames(t: int) -> None:
    encoder = SpeechEncoder(load_config("paper").speech_encoder).double().eval()
    assert encoder.receptive_field == 33
    feats = torch.randn(1, 80, 81, dtype=torch.float64, requires_grad=True)
    encoder(feats)[0, t].sum().backward()
    touched = (feats.grad[0].abs().sum(dim=1) > 0).nonzero().flatten().tolist()
    assert touched == list(range(max(0, t - 32), t + 1))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_speech_encoder_step_equals_forward_over_300_frames(dtype: torch.dtype) -> None:
    encoder = SpeechEncoder(load_config("paper").speech_encoder).to(dtype).eval()
    feats = torch.randn(2, 300, 81, dtype=dtype)
    with torch.no_grad():
        torch.testing.assert_close(_step_all(encoder, feats, encoder.init_state(2)), encoder(feats))


@pytest.mark.parametrize("length", [128, 200, 512])
def test_style_encoder_takes_any_clip_length(small_model: GestureModel, length: int) -> None:
    with torch.no_grad():
        mu, logvar = small_model.encode_style(torch.randn(2, length, POSE_DIM))
    assert mu.shape == logvar.shape == (2, 64)
    assert torch.isfinite(mu).all() and torch.isfinite(logvar).all()


def test_style_sample_seeded_and_temperature_scales_sigma() -> None:
    mu, logvar = torch.randn(4, 64), torch.randn(4, 64)
    torch.testing.assert_close(StyleEncoder.sample(mu, logvar, 7, temperature=0.0), mu)
    one, again = StyleEncoder.sample(mu, logvar, 7), StyleEncoder.sample(mu, logvar, 7)
    torch.testing.assert_close(one, again)
    half = StyleEncoder.sample(mu, logvar, 7, temperature=0.5)
    torch.testing.assert_close(half - mu, 0.5 * (one - mu))
    assert not torch.allclose(one, StyleEncoder.sample(mu, logvar, 8))


def test_model_forward_shapes_and_train_mode_samples_the_style(small_model: GestureModel) -> None:
    audio, clip, y0 = torch.randn(2, 9, 81), torch.randn(2, 128, POSE_DIM), torch.zeros(POSE_DIM)
    with torch.no_grad():
        pred, mu, logvar, _ = small_model(audio, clip, y0)
        assert pred.shape == (2, 9, POSE_DIM) and mu.shape == logvar.shape == (2, 64)
        torch.testing.assert_close(pred, small_model.generate(audio, mu, y0))
        small_model.train()
        try:
            sampled, _, _, _ = small_model(audio, clip, y0)
        finally:
            small_model.eval()
    assert not torch.allclose(sampled, pred)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_model_step_equals_forward_over_300_frames(small_model: GestureModel, dtype: torch.dtype) -> None:
    model = small_model.to(dtype)
    try:
        audio = torch.randn(2, 300, 81, dtype=dtype)
        style = torch.randn(2, 64, dtype=dtype)
        y0 = torch.randn(2, POSE_DIM, dtype=dtype)
        with torch.no_grad():
            offline = model.generate(audio, style, y0)
            live = _step_all(model, audio, model.init_state(2, style, y0))
        torch.testing.assert_close(live, offline)
    finally:
        small_model.float()


def test_paper_model_step_equals_forward() -> None:
    model = GestureModel(load_config("paper"), POSE_DIM).eval()
    audio, clip = torch.randn(1, 20, 81), torch.randn(1, 128, POSE_DIM)
    with torch.no_grad():
        pred, mu, _, _ = model(audio, clip, torch.zeros(POSE_DIM))
        live = _step_all(model, audio, model.init_state(1, mu, torch.zeros(POSE_DIM)))
    assert pred.shape == (1, 20, POSE_DIM)
    torch.testing.assert_close(live, pred)


def test_model_is_causal_in_audio(small_model: GestureModel) -> None:
    audio = torch.randn(1, 60, 81)
    changed = audio.clone()
    changed[:, 40:] += 1.0
    style, y0 = torch.randn(64), torch.zeros(POSE_DIM)
    with torch.no_grad():
        before, after = small_model.generate(audio, style, y0), small_model.generate(changed, style, y0)
    torch.testing.assert_close(after[:, :40], before[:, :40], rtol=0.0, atol=0.0)
    assert not torch.allclose(after[:, 40:], before[:, 40:])


def test_state_clone_branches_and_batch_rows_are_independent(small_model: GestureModel) -> None:
    audio, style, y0 = torch.randn(2, 12, 81), torch.randn(2, 64), torch.zeros(POSE_DIM)
    with torch.no_grad():
        state = small_model.init_state(2, style, y0)
        _step_all(small_model, audio[:, :6], state)
        branch = state.clone()
        first = _step_all(small_model, audio[:, 6:], state)
        second = _step_all(small_model, audio[:, 6:], branch)
        alone = small_model.generate(audio[1:], style[1:], y0)
    torch.testing.assert_close(first, second)
    torch.testing.assert_close(first[1:], alone[:, 6:])


def test_restyle_changes_film_but_not_motion_state(small_model: GestureModel) -> None:
    style_a, style_b, y0 = torch.randn(64), torch.randn(64), torch.zeros(POSE_DIM)
    audio = torch.randn(1, 5, 81)
    with torch.no_grad():
        state = small_model.init_state(1, style_a, y0)
        _step_all(small_model, audio, state)
        hidden = state.generator.hidden.clone()
        small_model.restyle(state, style_b)
        expected = small_model.init_state(1, style_b, y0).generator
    torch.testing.assert_close(state.generator.gamma, expected.gamma)
    torch.testing.assert_close(state.generator.beta, expected.beta)
    torch.testing.assert_close(state.generator.hidden, hidden)


def test_film_modulates_the_layer_output_as_one_plus_gamma_times_h_plus_beta(small_model: GestureModel) -> None:
    model = copy.deepcopy(small_model)
    hidden = model.generator.gru_size
    last = model.generator.film[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.cat([torch.full((hidden,), -1.0), torch.linspace(-1.0, 1.0, hidden)]))
        poses = model.generate(torch.randn(1, 6, 81), torch.randn(64), torch.zeros(POSE_DIM))
        expected = model.generator.out(torch.linspace(-1.0, 1.0, hidden))
    torch.testing.assert_close(poses[0], expected.expand(6, POSE_DIM))


def test_wrong_feature_sizes_are_user_errors(small_model: GestureModel) -> None:
    with pytest.raises(GesturecastError, match="audio features"):
        small_model.generate(torch.randn(1, 5, 80), torch.zeros(64), torch.zeros(POSE_DIM))
    with pytest.raises(GesturecastError, match="style clip"):
        small_model.encode_style(torch.randn(1, 128, POSE_DIM + 1))
    with pytest.raises(GesturecastError, match="initial pose"):
        small_model.init_state(2, torch.zeros(64), torch.zeros(3, POSE_DIM))


def _conv(k: int, c_in: int, c_out: int) -> int:
    return k * c_in * c_out + c_out


def _gru(n_in: int, h: int) -> int:
    return 3 * (n_in * h + h * h + 2 * h)


def _linear(n_in: int, n_out: int) -> int:
    return n_in * n_out + n_out


def test_paper_parameter_counts_match_the_layer_formulas() -> None:
    d = 411
    speech = _conv(3, 81, 64) + _conv(31, 64, 64) + _linear(64, 64)
    style = _conv(3, d, 512) + 2 * 512 + _conv(3, 512, 512) + 2 * 512 + 2 * _gru(512, 512) + _linear(1024, 2 * 64)
    generator = _gru(64 + d, 1024) + _gru(1024, 1024) + 2 * _linear(64, 2 * 1024) + _linear(1024, d)
    counts = parameter_counts(GestureModel(load_config("paper"), d))
    assert counts == {
        "speech_encoder": speech,
        "style_encoder": style,
        "generator": generator,
        "total": speech + style + generator,
    }
