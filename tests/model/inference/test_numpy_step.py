"""The packed fp32 inference copy (pre-transposed generator weights) and the numpy step against the original
networks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from threadpoolctl import threadpool_info
from torch import nn

from gesturecast.model.core.threads import set_threads
from gesturecast.model.features.motion_decoding import features_to_world
from gesturecast.model.features.speech_features import SpeechFeatureConfig, speech_features
from gesturecast.model.inference.int8 import is_quantized, quantize_model
from gesturecast.model.inference.numpy_step import (
    ROWWISE_MAX_ROWS,
    ROWWISE_MIN_WEIGHTS,
    NumpyStepModel,
    PackedGRUCell,
    PackedLinear,
    pack_model,
    product,
)
from gesturecast.model.inference.pretrained import PretrainedModel, default_model_path
from gesturecast.model.nets.config import load_config
from gesturecast.model.nets.networks import GestureModel
from helpers.data import real_speech

POSE_DIM = 48


@pytest.fixture(scope="module")
def model() -> GestureModel:
    torch.set_num_threads(1)
    torch.manual_seed(3)
    return GestureModel(load_config("default"), POSE_DIM).eval()  # the small size with the choice latent


@pytest.fixture(scope="module")
def wide_model() -> GestureModel:
    """GRU cells wide enough (512: 512 x 1536 weights) for the numpy step's row-by-row products."""
    torch.manual_seed(4)
    cfg = load_config("small")
    cfg = dataclasses.replace(cfg, generator=dataclasses.replace(cfg.generator, gru_size=512))
    return GestureModel(cfg, POSE_DIM).eval()


def test_packed_cell_is_the_gru_cell_math() -> None:
    torch.manual_seed(0)
    cell = nn.GRUCell(40, 32)
    x, h = torch.randn(5, 40), torch.randn(5, 32)
    torch.testing.assert_close(PackedGRUCell(cell)(x, h), cell(x, h), rtol=0, atol=2e-6)
    linear = nn.Linear(32, 7)
    torch.testing.assert_close(PackedLinear(linear)(h), linear(h), rtol=0, atol=2e-6)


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


def test_packing_a_quantized_model_keeps_its_int8_modules(model: GestureModel) -> None:
    packed = pack_model(quantize_model(model))
    assert is_quantized(packed.generator)
    assert not any(isinstance(m, (PackedGRUCell, PackedLinear)) for m in packed.modules())


def _leaves(state) -> list[torch.Tensor]:
    """The tensors of a GestureState, in a fixed order."""
    return [
        state.speech.conv_1.buffer,
        state.speech.conv_2.buffer,
        state.generator.hidden,
        state.generator.prev,
        state.generator.gamma,
        state.generator.beta,
    ]


def test_product_is_the_matrix_product_for_every_batch_size() -> None:
    rng = np.random.default_rng(0)
    large = rng.standard_normal((1024, 512)).astype(np.float32)  # 2^19 weights: rows 2..8 go one at a time
    small = rng.standard_normal((64, 48)).astype(np.float32)
    assert large.size >= ROWWISE_MIN_WEIGHTS > small.size
    for weight in (large, small):
        for rows in range(1, ROWWISE_MAX_ROWS + 3):
            x = rng.standard_normal((rows, weight.shape[0])).astype(np.float32)
            got = product(x, weight)
            assert got.shape == (rows, weight.shape[1]) and got.dtype == np.float32
            np.testing.assert_allclose(got, x.astype(np.float64) @ weight, rtol=0, atol=1e-3)


@pytest.mark.parametrize("model_name", ["model", "wide_model"])
def test_numpy_step_is_the_torch_step_over_300_frames_with_a_restyle(
    model_name: str, request: pytest.FixtureRequest
) -> None:
    model = request.getfixturevalue(model_name)
    packed = pack_model(model)
    numpy_model = NumpyStepModel(packed)
    frames = torch.randn(300, 3, model.speech_encoder.in_dim)
    styles = torch.randn(2, 3, model.cfg.style_encoder.latent_dim)
    y0 = torch.randn(POSE_DIM)
    with torch.no_grad():
        torch_state, numpy_state = packed.init_state(3, styles[0], y0), numpy_model.init_state(3, styles[0], y0)
        for t in range(300):
            if t == 150:  # a style switch mid-stream: the cached FiLM changes, the motion state stays
                packed.restyle(torch_state, styles[1])
                numpy_model.restyle(numpy_state, styles[1])
            expected, _ = packed.step(frames[t], torch_state)
            got, _ = numpy_model.step(frames[t], numpy_state)
            assert got.dtype == torch.float32 and got.shape == (3, POSE_DIM)
            torch.testing.assert_close(got, expected, rtol=0, atol=1e-5)
    for a, b in zip(_leaves(numpy_state), _leaves(torch_state)):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-5)
    assert numpy_state.speech.conv_2.pos == torch_state.speech.conv_2.pos
    assert not torch.equal(frames[0], frames[1])  # the rows differ, so a mixed-up row would fail above


def test_numpy_step_runs_on_a_state_made_with_autograd_on(model: GestureModel) -> None:
    """init_state and restyle outside torch.no_grad (as a caller may) must not leave tensors numpy cannot read."""
    numpy_model = NumpyStepModel(pack_model(model))
    state = numpy_model.init_state(1, torch.randn(model.cfg.style_encoder.latent_dim), torch.zeros(POSE_DIM))
    numpy_model.restyle(state, torch.randn(model.cfg.style_encoder.latent_dim))
    assert not state.generator.gamma.requires_grad
    y, _ = numpy_model.step(torch.randn(1, model.speech_encoder.in_dim), state)
    assert y.shape == (1, POSE_DIM) and torch.isfinite(y).all()


def test_numpy_step_shares_the_packed_weights_and_needs_them(model: GestureModel) -> None:
    packed = pack_model(model)
    numpy_model = NumpyStepModel(packed)
    assert np.shares_memory(numpy_model.cells[0][0], packed.generator.cells[0].weight_ih_t.numpy())
    with pytest.raises(TypeError, match="packed"):
        NumpyStepModel(model)


def test_set_threads_limits_numpy_blas_too() -> None:
    blas = [info for info in threadpool_info() if info["user_api"] == "blas"]
    assert blas, "numpy's BLAS was not found by threadpoolctl"
    before = torch.get_num_threads()
    try:
        set_threads(1)
        assert torch.get_num_threads() == 1
        assert all(info["num_threads"] == 1 for info in threadpool_info() if info["user_api"] == "blas")
    finally:
        set_threads(before)


def test_numpy_step_stays_within_float_rounding_of_torch_over_60s_of_real_speech() -> None:
    """The shipped default model stepped closed loop for 60 s by both backends: joint positions (cm, root
    integrated) agree to float32 rounding, so the numpy default streams what the torch model streams."""
    model = PretrainedModel.load(default_model_path())
    audio = real_speech(60.0, lead=2.5)
    feats = model.audio_features(speech_features(audio, SpeechFeatureConfig(fps=int(model.fps))))
    assert feats.shape[0] >= 1800
    embedding = model.style_embedding(next(iter(model.styles)))
    positions = []
    for backend in (model.inference_model, model.numpy_model):
        state = backend.init_state(1, embedding, model.initial_pose())
        with torch.no_grad():
            steps = torch.cat([backend.step(feats[t : t + 1], state)[0] for t in range(feats.shape[0])])
        features = model.motion_norm.invert(steps.double().numpy())
        positions.append(features_to_world(features, model.layout, model.skeleton, model.fps)[1])
    error = np.linalg.norm(positions[0] - positions[1], axis=-1)
    assert error.max() < 1e-2
    assert np.ptp(positions[0], axis=0).max() > 5.0  # the motion is not still, so agreeing means something
