"""The speed- and acceleration-profile loss terms on hand-made motion with known answers."""

from __future__ import annotations

import torch

from gesturecast.model.losses import motion_profiles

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
