"""The numpy choice posterior against torch's ChoiceEncoder, the prior fitted to a clip's choices, and a BVH exemplar
styling generation with its own prior."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.features.hand_share import HAND_DIMS, HAND_LOGVAR, segment_hand_share
from gesturecast.model.features.motion_decoding import features_to_motion
from gesturecast.model.geometry.bvh import read_bvh, write_bvh
from gesturecast.model.geometry.skeleton import restore_joints
from gesturecast.model.inference.generate import features_to_full_motion, generate_features, generate_files
from gesturecast.model.inference.numpy_choice import (
    CLIP_Z,
    FULL_PRIOR_SEGMENTS,
    MAX_CLIP_FRAMES,
    MAX_OUTSIDE,
    NumpyChoiceEncoder,
    clip_choice_prior,
    posterior_input,
    share_outside,
)
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.nets.choice_noise import prior_latent
from gesturecast.model.nets.config import load_config
from gesturecast.model.nets.networks import GestureModel

POSE_DIM = 40


def _model(seed: int) -> GestureModel:
    """The default config's networks at random weights, the hand share read from random feature dimensions."""
    torch.manual_seed(seed)
    model = GestureModel(load_config("default"), POSE_DIM).eval()
    rng = np.random.default_rng(seed)
    dims = rng.choice(POSE_DIM, size=(2, HAND_DIMS), replace=False)
    model.choice_encoder.read_hands(dims, rng.standard_normal(dims.shape), rng.uniform(0.5, 2.0, dims.shape))
    return model


def _weights(model: GestureModel) -> dict[str, np.ndarray]:
    return {name: value.detach().numpy().copy() for name, value in model.state_dict().items()}


@pytest.mark.parametrize("frames", [1, 29, 30, 75, 512])
def test_numpy_choice_encoder_is_torchs(frames: int) -> None:
    model = _model(frames)
    clip = np.random.default_rng(frames).standard_normal((frames, POSE_DIM)).astype(np.float32)
    with torch.no_grad():
        mu, logvar = model.choice_encoder(torch.from_numpy(clip)[None])
    got_mu, got_logvar = NumpyChoiceEncoder(_weights(model), model.cfg, POSE_DIM).encode(clip)
    segments = -(-frames // model.cfg.generator.choice_frames)
    assert got_mu.dtype == np.float32 and got_mu.shape == (segments, model.cfg.generator.choice_dim)
    np.testing.assert_allclose(got_mu, mu[0].numpy(), rtol=1e-4, atol=2e-5)
    np.testing.assert_allclose(got_logvar, logvar[0].numpy(), rtol=1e-4, atol=2e-5)
    encoder = model.choice_encoder
    hands = segment_hand_share(
        clip,
        *(b.numpy() for b in (encoder.hand_dims, encoder.hand_mean, encoder.hand_std)),
        model.cfg.generator.choice_frames,
    )
    np.testing.assert_allclose(got_mu[:, -1], hands, rtol=1e-5, atol=1e-6)
    assert (got_logvar[:, -1] == np.float32(HAND_LOGVAR)).all()


def test_a_clip_of_the_wrong_width_is_a_clear_error() -> None:
    model = _model(0)
    encoder = NumpyChoiceEncoder(_weights(model), model.cfg, POSE_DIM)
    with pytest.raises(GesturecastError, match=rf"choice clip features must have shape \(frames>=1, {POSE_DIM}\)"):
        encoder.encode(np.zeros((10, POSE_DIM + 1), np.float32))


def test_the_clip_prior_holds_the_moments_of_its_segments() -> None:
    rng = np.random.default_rng(3)
    base = rng.normal(0.0, 1.0, (12, 1))
    mu = np.concatenate([base + rng.normal(0.5, 0.3, (12, 4)), rng.normal(0.0, 1.0, (12, 4))], axis=1)  # 4 correlated
    logvar = rng.normal(-1.0, 0.3, (12, 8))
    learned = (np.zeros(8, np.float32), np.ones(8, np.float32))
    mean, factor = clip_choice_prior(mu, logvar, learned)
    draws = np.concatenate([rng.normal(m, np.exp(0.5 * lv), (20000, 8)) for m, lv in zip(mu, logvar)])
    np.testing.assert_allclose(mean, draws.mean(axis=0), atol=0.02)  # the mixture's mean and covariance
    np.testing.assert_allclose(factor @ factor.T, np.cov(draws.T), atol=0.03)
    assert mean.dtype == factor.dtype == np.float32 and np.abs(mean - mu.mean(axis=0)).max() < 1e-6
    assert np.array_equal(factor, np.tril(factor)) and (factor @ factor.T)[0, 1] > 0.5  # correlations kept
    latents = prior_latent(mean, factor, rng.standard_normal((50000, 8)).astype(np.float32))
    np.testing.assert_allclose(np.cov(latents.T), np.cov(draws.T), atol=0.06)
    short_mean, short_factor = clip_choice_prior(mu[:1], logvar[:1], learned)
    weight = 1 / FULL_PRIOR_SEGMENTS  # one segment says little: mostly the learned prior
    np.testing.assert_allclose(short_mean, weight * mu[0], rtol=1e-6)
    np.testing.assert_allclose(np.diag(short_factor), weight * np.exp(0.5 * logvar[0]) + (1 - weight), rtol=1e-5)


def test_a_bvh_exemplar_brings_its_own_choice_prior(tmp_path: Path, data_dir: Path) -> None:
    """The shipped model styled by a clip of its rest pose with the arms swinging: the prior is the one fitted to the
    clip's own choices, not the embedding's learned prior; a blend falls back to the learned one; `generate` draws
    the clip's choices from it."""
    model = PretrainedModel.load("default")
    rest = model.motion_norm.invert(model.initial_pose().astype(np.float64))
    swing = np.sin(np.linspace(0, 20, 240))[:, None] * np.random.default_rng(0).standard_normal(model.pose_dim)
    clip = rest[None] + 0.4 * swing * model.motion_norm.std
    path = tmp_path / "exemplar.bvh"
    motion = features_to_motion(clip, model.layout, model.skeleton, model.fps)
    write_bvh(path, restore_joints(motion, model.full_skeleton))

    embedding = model.style_embedding(str(path))
    learned = model.numpy_model.choice_prior_of(embedding)
    features = model.style_clip_features(path, MAX_CLIP_FRAMES)
    assert share_outside(features, model.motion_norm.constant()) <= MAX_OUTSIDE
    read = posterior_input(features, model.motion_norm.constant())
    expected = clip_choice_prior(*model.choice_encoder.encode(read), learned)
    mean, factor = model.choice_prior(str(path), embedding)
    np.testing.assert_array_equal(mean, expected[0])
    np.testing.assert_array_equal(factor, expected[1])
    assert np.abs(mean - learned[0]).max() > 0.05  # the clip's choices are not what its embedding predicts
    blended = model.choice_prior(str(path), embedding, blend=[("neutral", 0.5)])
    np.testing.assert_array_equal(blended[0], learned[0])
    np.testing.assert_array_equal(blended[1], np.diag(learned[1]))

    wav = data_dir / "speech" / "arctic_a0007.wav"
    speech = load_audio(wav)
    (written,) = generate_files(model, wav, str(path), tmp_path / "out.bvh", seed=3)
    made = read_bvh(written)
    assert made.num_frames == generate_features(model, speech, embedding, 3, (mean, factor)).shape[0]
    own = features_to_full_motion(model, generate_features(model, speech, embedding, 3, (mean, factor)))
    other = features_to_full_motion(model, generate_features(model, speech, embedding, 3))
    np.testing.assert_allclose(made.positions, own.positions, atol=1e-3)
    assert np.abs(made.positions - other.positions).max() > 0.1


def test_a_clip_moving_where_the_training_motion_never_did_keeps_the_learned_prior(data_dir: Path) -> None:
    """A real take on another skeleton, retargeted onto the shipped model trained on the procedural corpus: a third of
    its values lie beyond CLIP_Z, where the posterior was never trained, so its choices come from the learned prior."""
    model = PretrainedModel.load("default")
    path = data_dir / "bvh" / "test_freebvh.bvh"
    assert share_outside(model.style_clip_features(path), model.motion_norm.constant()) > 10 * MAX_OUTSIDE
    embedding = model.style_embedding(str(path))
    mean, factor = model.choice_prior(str(path), embedding)
    learned = model.numpy_model.choice_prior_of(embedding)
    np.testing.assert_array_equal(mean, learned[0])
    np.testing.assert_array_equal(factor, np.diag(learned[1]))


def test_the_posterior_reads_constant_dimensions_as_their_mean_and_the_rest_clamped() -> None:
    clip = np.array([[9.0, -9.0, 1.5], [0.5, 2.0, -30.0]], np.float32)
    constant = np.array([False, False, True])
    np.testing.assert_array_equal(posterior_input(clip, constant), [[CLIP_Z, -CLIP_Z, 0.0], [0.5, 2.0, 0.0]])
    assert share_outside(clip, constant) == 0.5
