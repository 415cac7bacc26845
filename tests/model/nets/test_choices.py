"""The choice latent: the live schedule equals the offline path, the sequence forward equals the frame step restyled
with each frame's condition, the posterior pools per segment, and different draws give different motion."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.nets.choice_noise import ChoiceSchedule, blend_weight, choice_path
from gesturecast.model.nets.choices import ChoiceEncoder
from gesturecast.model.nets.config import load_config
from gesturecast.model.nets.networks import GestureModel

POSE_DIM = 20


def _choice_model(dim: int = 4, segment: int = 6, blend: int = 3) -> GestureModel:
    cfg = load_config("small")
    generator = dataclasses.replace(
        cfg.generator, gru_size=32, choice_dim=dim, choice_frames=segment, choice_blend=blend
    )
    return GestureModel(dataclasses.replace(cfg, generator=generator), POSE_DIM).eval()


def test_blend_weight_rises_over_the_blend_frames_of_each_later_segment() -> None:
    weights = blend_weight(np.arange(12), 4, 2)
    np.testing.assert_allclose(weights, [1, 1, 1, 1, 0.5, 1, 1, 1, 0.5, 1, 1, 1])


@pytest.mark.parametrize("segment,blend", [(5, 1), (6, 3), (30, 8)])
def test_the_live_schedule_steps_through_the_offline_path(segment: int, blend: int) -> None:
    frames = 4 * segment + 3
    live = ChoiceSchedule(3, segment, blend, seed=11)
    rows = []
    for _ in range(frames):  # as a stream does: advance, then step with the latent
        before = live.noise.copy()
        changed = live.advance()
        assert changed == (not np.array_equal(before, live.noise))
        rows.append(live.noise.copy())
    offline = choice_path(torch.from_numpy(live.segments(frames))[None], frames, segment, blend)[0]
    np.testing.assert_array_equal(np.stack(rows), offline.numpy())


def test_seeds_repeat_and_differ() -> None:
    one, two, other = ChoiceSchedule(8, 30, 8, seed=1), ChoiceSchedule(8, 30, 8, seed=1), ChoiceSchedule(8, 30, 8, 2)
    np.testing.assert_array_equal(one.segments(100), two.segments(100))
    assert not np.allclose(one.segments(100), other.segments(100))
    one.advance()
    one.reset()
    np.testing.assert_array_equal(one.noise, two.noise)


def test_a_path_needs_a_latent_per_segment() -> None:
    with pytest.raises(GesturecastError, match="segment latents"):
        choice_path(torch.zeros(1, 2, 3), 13, 6, 2)


def test_the_posterior_pools_each_segment_on_its_own() -> None:
    encoder = ChoiceEncoder(POSE_DIM, 16, 4, segment=5).eval()
    motion = torch.randn(2, 17, POSE_DIM)
    mu, logvar = encoder(motion)
    assert mu.shape == logvar.shape == (2, 4, 4)
    changed = motion.clone()
    changed[:, 15:] += 3.0  # the fourth segment: the two convolutions see 4 frames either side, so not the first two
    mu_changed, _ = encoder(changed)
    torch.testing.assert_close(mu_changed[:, :2], mu[:, :2])
    assert not torch.allclose(mu_changed[:, 3], mu[:, 3])


def test_forward_with_choices_equals_steps_restyled_each_frame() -> None:
    model = _choice_model()
    frames, generator = 25, model.generator
    audio, style, y0 = torch.randn(2, frames, 81), torch.randn(2, 64), torch.zeros(POSE_DIM)
    schedules = [ChoiceSchedule(4, 6, 3, seed=s) for s in (3, 4)]
    choices = torch.stack([choice_path(torch.from_numpy(c.segments(frames))[None], frames, 6, 3)[0] for c in schedules])
    with torch.no_grad():
        offline = model.generate(audio, style, y0, choices)
        state = model.init_state(2, generator.condition(style, choices[:, 0]), y0)
        live = []
        for t in range(frames):
            model.restyle(state, generator.condition(style, choices[:, t]))
            live.append(model.step(audio[:, t], state)[0])
    torch.testing.assert_close(torch.stack(live, dim=1), offline)


def test_choices_change_the_motion_and_a_style_alone_means_zeros() -> None:
    model = _choice_model()
    frames = 30
    audio, style, y0 = torch.randn(1, frames, 81), torch.randn(1, 64), torch.zeros(POSE_DIM)
    paths = [
        choice_path(torch.from_numpy(ChoiceSchedule(4, 6, 3, seed=s).segments(frames))[None], frames, 6, 3)
        for s in (1, 2)
    ]
    with torch.no_grad():
        one, two = (model.generate(audio, style, y0, p) for p in paths)
        mean = model.generate(audio, style, y0)
        zeros = model.generate(audio, style, y0, torch.zeros(1, frames, 4))
    assert (one - two).abs().mean() > 1e-3
    torch.testing.assert_close(mean, zeros)


def test_training_forward_returns_the_posterior_per_segment() -> None:
    model = _choice_model().train()
    audio, clip, y0 = torch.randn(2, 20, 81), torch.randn(2, 128, POSE_DIM), torch.zeros(POSE_DIM)
    pred, _, _, choices = model(audio, clip, y0, torch.randn(2, 20, POSE_DIM))
    assert pred.shape == (2, 20, POSE_DIM)
    assert choices is not None and choices[0].shape == (2, 4, 4)
    pred.abs().mean().backward()
    assert model.choice_encoder.head.weight.grad is not None


def test_an_unfitted_prior_is_n01_and_a_fitted_one_maps_the_noise_affinely() -> None:
    model = _choice_model()
    assert model.choice_prior is None
    generator = dataclasses.replace(model.cfg.generator, choice_prior_channels=16)
    with_prior = GestureModel(dataclasses.replace(model.cfg, generator=generator), POSE_DIM).eval()
    style, noise = torch.randn(3, 64), torch.randn(3, 10, 4)
    with torch.no_grad():
        torch.testing.assert_close(with_prior.choice_latent(style[:, None], noise), noise)
        torch.nn.init.normal_(with_prior.choice_prior.head.weight)
        mean, logvar = with_prior.choice_prior(style)
        latent = with_prior.choice_latent(style[:, None], noise)
    torch.testing.assert_close(latent, mean[:, None] + (0.5 * logvar[:, None]).exp() * noise)
    assert not torch.allclose(mean[0], mean[1])  # the prior depends on the style


def test_fitting_the_prior_moves_each_style_to_its_posteriors(prepared_take) -> None:
    from gesturecast.model.training.choice_prior import collect_posteriors, fit_choice_prior
    from gesturecast.model.training.dataset import PreparedData, WindowSampler
    from gesturecast.model.training.losses import gaussian_kl, kl_divergence
    from gesturecast.model.training.train import TrainingSetup

    torch.manual_seed(0)
    cfg = load_config("default")
    setup = TrainingSetup.from_data(PreparedData.load(prepared_take))
    model = GestureModel(cfg, setup.layout.dim)
    with torch.no_grad():
        model.choice_encoder.head.bias[:4] += 1.5  # posteriors far from N(0, I), as a style's can be
    windows = setup.window_args(cfg.train)
    kl = fit_choice_prior(model, windows, 64, seed=5)
    style, mu, logvar = collect_posteriors(model, WindowSampler(**windows, seed=77), 64)  # other windows
    with torch.no_grad():
        assert kl is not None and float(gaussian_kl(mu, logvar, *model.choice_prior(style))) < 0.5 * float(
            kl_divergence(mu, logvar)
        )
        mean, _ = model.choice_prior(style[:1])
    assert mean[0, :4].min() > 1.0 and mean[0, 4:].abs().max() < 0.5


def test_the_training_forward_hands_the_loss_the_prior_of_the_windows_style() -> None:
    model = _choice_model()
    generator = dataclasses.replace(model.cfg.generator, choice_prior_channels=16)
    model = GestureModel(dataclasses.replace(model.cfg, generator=generator), POSE_DIM).eval()
    torch.nn.init.normal_(model.choice_prior.head.weight)
    audio, clip, y0 = torch.randn(2, 20, 81), torch.randn(2, 128, POSE_DIM), torch.zeros(POSE_DIM)
    _, mu, _, terms = model(audio, clip, y0, torch.randn(2, 20, POSE_DIM))
    prior_mu, prior_logvar = model.choice_prior(mu)  # eval: the style is the encoder's mean
    torch.testing.assert_close(terms.prior_mu, prior_mu[:, None].expand(-1, 4, -1))
    torch.testing.assert_close(terms.prior_logvar, prior_logvar[:, None].expand(-1, 4, -1))
    without = _choice_model()
    _, _, _, plain = without(audio, clip, y0, torch.randn(2, 20, POSE_DIM))
    assert not plain.prior_mu.any() and not plain.prior_logvar.any()  # N(0, I)
