"""The profile loss terms (speed, acceleration, place, turn, mirror) and the Gaussian KLs on hand-made inputs with
known answers, and which prior the choice KL goes towards."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from gesturecast.model.features.motion_features import FeatureLayout
from gesturecast.model.geometry.rotations import matrix_to_sixd
from gesturecast.model.nets.config import load_config
from gesturecast.model.nets.networks import GestureModel
from gesturecast.model.training.dataset import PreparedData, WindowSampler
from gesturecast.model.training.losses import (
    GestureLoss,
    gaussian_kl,
    kl_divergence,
    mirror_agreement,
    motion_profiles,
    pose_profiles,
    turn_speeds,
)
from gesturecast.model.training.train import TrainingSetup

FPS = 30.0


def _line(steps: list[float]) -> torch.Tensor:
    """One joint moving along x by the given per-frame steps: world positions (1, T, 1, 3)."""
    x = torch.cumsum(torch.tensor([0.0] + steps, dtype=torch.float64), dim=0)
    return torch.stack([x, torch.zeros_like(x), torch.zeros_like(x)], dim=-1)[None, :, None]


def test_same_motion_at_other_times_costs_nothing() -> None:
    target = _line([0.0, 2.0, 2.0, 0.0, 0.0, 3.0, 3.0, 0.0])
    later = _line([0.0, 3.0, 3.0, 0.0, 0.0, 2.0, 2.0, 0.0])  # the same two movements, in the other order
    for pred in (target, later):
        speed, acceleration = motion_profiles(pred, target, FPS)
        assert speed.item() < 1e-3 and acceleration.item() < 1e-3


def test_holding_still_costs_the_mean_speed_and_acceleration() -> None:
    target = _line([0.0, 0.0, 2.0, 1.0, 0.0, 3.0])
    still = torch.zeros_like(target, requires_grad=True)
    speed, acceleration = motion_profiles(still, target, FPS)
    assert abs(speed.item() - FPS * 6.0 / 6) < 1e-2  # steps sum to 6 over 6 frames
    assert abs(acceleration.item() - FPS * FPS * (0 + 2 + 1 + 1 + 3) / 5) < 1e-1  # |changes of step| over 5
    (speed + acceleration).backward()
    assert torch.isfinite(still.grad).all()


def test_jitter_at_the_right_speed_costs_acceleration_only() -> None:
    smooth = _line([1.0] * 8)
    jitter = _line([1.0, -1.0] * 4)  # the same speed at every frame, reversing every frame
    speed, acceleration = motion_profiles(jitter, smooth, FPS)
    assert speed.item() < 1e-3
    assert abs(acceleration.item() - FPS * FPS * 2.0) < 1e-1


def test_place_profile_ignores_timing_and_charges_a_shrunk_gesture_space() -> None:
    target = _line([0.0, 2.0, 2.0, 0.0, 0.0, -3.0, -3.0, 0.0])
    reordered = target.flip(1)  # the same places visited backwards in time
    still_turn = torch.zeros(1, target.shape[1], 1)
    place, turn = pose_profiles(reordered, target, still_turn, still_turn)
    assert place.item() < 1e-9 and turn.item() < 1e-9
    shrunk = (target * 0.5).requires_grad_()
    place, _ = pose_profiles(shrunk, target, still_turn, still_turn)
    # only x varies: half of the mean |x| over the frames, over the three coordinates
    assert abs(place.item() - target[..., 0].abs().mean().item() * 0.5 / 3) < 1e-9
    place.backward()
    assert torch.isfinite(shrunk.grad).all()


def test_turn_speeds_come_from_the_decoded_rotations() -> None:
    """A joint turning about y by 0, 0.1, 0.3, 0.3 rad per frame (its 6-D rotation features), with angular-velocity
    features that say otherwise: the turn speeds are the angles' steps times fps."""
    layout = FeatureLayout(num_joints=2)
    angles = torch.tensor([0.0, 0.1, 0.4, 0.7, 1.0], dtype=torch.float64)
    matrices = torch.zeros(5, 3, 3, dtype=torch.float64)
    matrices[:, 0, 0] = matrices[:, 2, 2] = torch.cos(angles)
    matrices[:, 0, 2], matrices[:, 2, 0] = torch.sin(angles), -torch.sin(angles)
    matrices[:, 1, 1] = 1.0
    raw = torch.zeros(1, 5, layout.dim, dtype=torch.float64)
    sixd = layout.joints(raw, layout.rotations)
    sixd[0, :, 0] = matrix_to_sixd(torch.eye(3, dtype=torch.float64))
    sixd[0, :, 1] = matrix_to_sixd(matrices)
    raw[..., layout.angular_velocities] = 5.0
    speeds = turn_speeds(raw, layout, FPS)
    steps = torch.tensor([0.1, 0.3, 0.3, 0.3], dtype=torch.float64)
    assert torch.allclose(speeds[0, :, 1], 2.0 * torch.sin(steps / 2.0) * FPS, atol=1e-3)
    assert speeds[0, :, 0].max().item() < 1e-2
    world = torch.zeros(1, 4, 2, 3, dtype=torch.float64)
    _, turn = pose_profiles(world, world, torch.zeros_like(speeds), speeds)  # a model holding both joints still
    assert abs(turn.item() - speeds.mean().item()) < 1e-9


def test_mirror_agreement_of_mirrored_parallel_and_independent_hands() -> None:
    """Joint 0 (left) moves along x by a sine; joint 1 (right) mirrors it (-x), copies it (+x) or moves along y."""
    t = torch.arange(40, dtype=torch.float64) / FPS
    wave = torch.sin(2.0 * torch.pi * t)
    zero = torch.zeros_like(wave)
    left = torch.stack([wave, zero, zero], dim=-1)
    cases = {
        "mirrored": (torch.stack([-wave, zero, zero], dim=-1), 1.0),
        "parallel": (left, -1.0),
        "independent": (torch.stack([zero, wave, zero], dim=-1), 0.0),
    }
    for name, (right, expected) in cases.items():
        world = torch.stack([left, right], dim=1)[None]  # (1, T, 2, 3)
        value = mirror_agreement(world, [0], [1], FPS, lateral_axis=0)
        assert value.shape == (1, 1) and abs(value.item() - expected) < 1e-6, name


def test_gaussian_kl_is_zero_for_the_prior_itself_and_equals_the_standard_kl_against_n01() -> None:
    mu, logvar = torch.randn(5, 3, 8), torch.randn(5, 3, 8) * 0.5
    zeros = torch.zeros_like(mu)
    torch.testing.assert_close(gaussian_kl(mu, logvar, zeros, zeros), kl_divergence(mu, logvar))
    torch.testing.assert_close(gaussian_kl(mu, logvar, mu, logvar), torch.zeros(()))
    shifted = gaussian_kl(mu, logvar, mu + 1.0, logvar)
    torch.testing.assert_close(shifted, (0.5 * (-logvar).exp()).sum(-1).mean())  # (1 / sigma^2) / 2 per dim


@pytest.mark.parametrize("towards_prior", [False, True])
def test_the_choice_kl_trains_the_prior_and_the_style_code_only_when_asked(prepared_take, towards_prior) -> None:
    cfg = load_config("default")
    cfg = dataclasses.replace(cfg, loss=dataclasses.replace(cfg.loss, choice_prior_kl=towards_prior))
    setup = TrainingSetup.from_data(PreparedData.load(prepared_take))
    torch.manual_seed(0)
    model = GestureModel(cfg, setup.layout.dim).train()
    with torch.no_grad():
        torch.nn.init.normal_(model.choice_prior.head.weight, std=0.1)  # a trained prior (its head starts at zero)
    loss = GestureLoss(cfg.loss, setup.layout, setup.skeleton, setup.motion_norm, setup.scales, 30.0)
    batch = WindowSampler(**setup.window_args(cfg.train), seed=3).sample(2)
    pred, mu, logvar, choices = model(batch["audio"], batch["style"], setup.rest, batch["motion"])
    terms = loss(pred, batch["motion"], mu, logvar, 10**6, choices)
    expected = gaussian_kl(*choices) if towards_prior else kl_divergence(choices.mu, choices.logvar)
    torch.testing.assert_close(terms["choice_kl"], expected)
    terms["choice_kl"].backward()
    prior_grad = model.choice_prior.head.weight.grad
    style_grad = model.style_encoder.head.weight.grad
    if towards_prior:
        assert prior_grad is not None and prior_grad.abs().sum() > 0
        assert style_grad is not None and style_grad.abs().sum() > 0  # the style code predicts where choices lie
    else:
        assert prior_grad is None and style_grad is None
