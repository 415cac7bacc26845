"""The numpy live model (frame step, FiLM, choice prior) against the torch networks it mirrors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from threadpoolctl import threadpool_info

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.core.threads import set_threads
from gesturecast.model.features.motion_decoding import features_to_world
from gesturecast.model.features.speech_features import SpeechFeatureConfig, speech_features
from gesturecast.model.inference.numpy_step import ROWWISE_MAX_ROWS, ROWWISE_MIN_WEIGHTS, NumpyStepModel, product
from gesturecast.model.inference.pretrained import PretrainedModel, default_model_path
from gesturecast.model.inference.torch_step import TorchStepBackend
from gesturecast.model.nets.config import load_config
from gesturecast.model.nets.networks import GestureModel
from helpers.data import real_speech

POSE_DIM = 48


@pytest.fixture(scope="module")
def model() -> GestureModel:
    torch.set_num_threads(1)
    torch.manual_seed(3)
    cfg = load_config("default")  # the small size with the choice latent, and a learned prior of it
    return _randomised(GestureModel(cfg, POSE_DIM).eval())


@pytest.fixture(scope="module")
def wide_model() -> GestureModel:
    """GRU cells wide enough (512: 512 x 1536 weights) for the numpy step's row-by-row products."""
    torch.manual_seed(4)
    cfg = load_config("small")
    cfg = dataclasses.replace(cfg, generator=dataclasses.replace(cfg.generator, gru_size=512))
    return _randomised(GestureModel(cfg, POSE_DIM).eval())


def _randomised(model: GestureModel) -> GestureModel:
    """`model` with its choice prior's zero-initialised head made random, so that the prior is tested too."""
    if model.choice_prior is not None:
        with torch.no_grad():
            model.choice_prior.head.weight.normal_(0.0, 0.3)
            model.choice_prior.head.bias.normal_(0.0, 0.3)
    return model


def _numpy(model: GestureModel) -> NumpyStepModel:
    """The numpy twin of `model`, from its weights as a checkpoint gives them (numpy arrays)."""
    weights = {name: value.detach().numpy().copy() for name, value in model.state_dict().items()}
    return NumpyStepModel(weights, model.cfg, model.pose_dim)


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
    numpy_model = _numpy(model)
    rng = np.random.default_rng(0)
    frames = rng.standard_normal((300, 3, model.speech_encoder.in_dim)).astype(np.float32)
    styles = rng.standard_normal((2, 3, model.generator.cond_dim)).astype(np.float32)  # full conditions
    y0 = rng.standard_normal(POSE_DIM).astype(np.float32)
    with torch.no_grad():
        torch_state = model.init_state(3, torch.from_numpy(styles[0]), torch.from_numpy(y0))
        numpy_state = numpy_model.init_state(3, styles[0], y0)
        for t in range(300):
            if t == 150:  # a style switch mid-stream: the cached FiLM changes, the motion state stays
                model.restyle(torch_state, torch.from_numpy(styles[1]))
                numpy_model.restyle(numpy_state, styles[1])
            expected, _ = model.step(torch.from_numpy(frames[t]), torch_state)
            got, _ = numpy_model.step(frames[t], numpy_state)
            assert isinstance(got, np.ndarray) and got.dtype == np.float32 and got.shape == (3, POSE_DIM)
            np.testing.assert_allclose(got, expected.numpy(), rtol=0, atol=1e-5)
    for a, b in zip(_leaves(numpy_state), _leaves(torch_state)):
        assert isinstance(a, np.ndarray)
        np.testing.assert_allclose(a, b.numpy(), rtol=0, atol=1e-5)
    assert numpy_state.speech.conv_2.pos == torch_state.speech.conv_2.pos
    assert not np.array_equal(frames[0, 0], frames[0, 1])  # the rows differ, so a mixed-up row would fail above


def test_numpy_film_and_choice_prior_are_the_torch_ones(model: GestureModel) -> None:
    numpy_model = _numpy(model)
    rng = np.random.default_rng(1)
    style = rng.standard_normal((4, model.cfg.style_encoder.latent_dim)).astype(np.float32)
    with torch.no_grad():
        mean, scale = model.choice_prior_of(torch.from_numpy(style))
        gamma, beta = model.generator.film_params(torch.from_numpy(style))  # a style alone: zero choice appended
    got_mean, got_scale = numpy_model.choice_prior_of(style)
    np.testing.assert_allclose(got_mean, mean.numpy(), rtol=0, atol=1e-6)
    np.testing.assert_allclose(got_scale, scale.numpy(), rtol=1e-6, atol=1e-6)
    assert np.ptp(got_mean) > 0.1 and np.ptp(got_scale) > 0.1  # a fitted-looking prior, not N(0, I)
    got_gamma, got_beta = numpy_model.film_params(numpy_model.condition(style))
    np.testing.assert_allclose(got_gamma, gamma.numpy(), rtol=0, atol=1e-6)
    np.testing.assert_allclose(got_beta, beta.numpy(), rtol=0, atol=1e-6)


def test_numpy_model_names_a_weight_that_does_not_fit(model: GestureModel) -> None:
    weights = {name: value.detach().numpy() for name, value in model.state_dict().items()}
    weights["generator.out.weight"] = weights["generator.out.weight"][:, :-1]
    with pytest.raises(GesturecastError, match=r"generator.out.weight is \[48, 255\] in the file, \[48, 256\]"):
        NumpyStepModel(weights, model.cfg, POSE_DIM)
    del weights["generator.out.weight"]
    with pytest.raises(GesturecastError, match="generator.out.weight is missing"):
        NumpyStepModel(weights, model.cfg, POSE_DIM)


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
    for backend in (TorchStepBackend(model.inference_model), model.numpy_model):
        state = backend.init_state(1, embedding, model.initial_pose())
        steps = np.concatenate([backend.step(feats[t : t + 1], state)[0] for t in range(feats.shape[0])])
        features = model.motion_norm.invert(steps.astype(np.float64))
        positions.append(features_to_world(features, model.layout, model.skeleton, model.fps)[1])
    error = np.linalg.norm(positions[0] - positions[1], axis=-1)
    assert error.max() < 1e-2
    assert np.ptp(positions[0], axis=0).max() > 5.0  # the motion is not still, so agreeing means something
