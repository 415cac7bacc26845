"""The numpy style encoder against torch's StyleEncoder (eval mode), on random weights and on the shipped model."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.inference.numpy_style import NumpyStyleEncoder
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.nets.config import load_config
from gesturecast.model.nets.networks import GestureModel

POSE_DIM = 40


def _weights(model: GestureModel) -> dict[str, np.ndarray]:
    return {name: value.detach().numpy().copy() for name, value in model.state_dict().items()}


@pytest.mark.parametrize("frames", [1, 2, 57, 300])
def test_numpy_style_encoder_is_torchs(frames: int) -> None:
    torch.manual_seed(frames)
    model = GestureModel(load_config("small"), POSE_DIM).eval()
    with torch.no_grad():  # LayerNorm's affine parameters start at 1 and 0: make them matter
        for norm in (model.style_encoder.norm_1, model.style_encoder.norm_2):
            norm.weight.normal_(1.0, 0.3)
            norm.bias.normal_(0.0, 0.3)
    clip = np.random.default_rng(frames).standard_normal((frames, POSE_DIM)).astype(np.float32)
    with torch.no_grad():
        mu, logvar = model.encode_style(torch.from_numpy(clip)[None])
    got_mu, got_logvar = NumpyStyleEncoder(_weights(model), model.cfg, POSE_DIM).encode(clip)
    assert got_mu.dtype == np.float32 and got_mu.shape == (model.cfg.style_encoder.latent_dim,)
    np.testing.assert_allclose(got_mu, mu[0].numpy(), rtol=1e-4, atol=2e-5)
    np.testing.assert_allclose(got_logvar, logvar[0].numpy(), rtol=1e-4, atol=2e-5)


def test_the_shipped_model_encodes_its_rest_pose_alike() -> None:
    """The default model's style encoder (and its real weights) on a clip of its rest pose with a sway."""
    model = PretrainedModel.load("default")
    sway = np.sin(np.linspace(0, 6, 120))[:, None] * np.random.default_rng(0).standard_normal(model.pose_dim)
    clip = (model.initial_pose() + 0.5 * sway).astype(np.float32)
    with torch.no_grad():
        mu, logvar = model.model.encode_style(torch.from_numpy(clip)[None])
    got_mu, got_logvar = model.style_encoder.encode(clip)
    np.testing.assert_allclose(got_mu, mu[0].numpy(), rtol=1e-4, atol=2e-5)
    np.testing.assert_allclose(got_logvar, logvar[0].numpy(), rtol=1e-4, atol=2e-5)
    assert np.abs(got_mu).max() > 1e-2  # a real summary, not zeros


def test_a_clip_of_the_wrong_width_is_a_clear_error() -> None:
    model = GestureModel(load_config("small"), POSE_DIM).eval()
    encoder = NumpyStyleEncoder(_weights(model), model.cfg, POSE_DIM)
    with pytest.raises(GesturecastError, match=rf"style clip features must have shape \(frames>=1, {POSE_DIM}\)"):
        encoder.encode(np.zeros((10, POSE_DIM + 1), np.float32))
