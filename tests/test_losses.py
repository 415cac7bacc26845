"""The speed-profile loss term on hand-made motion with known answers."""

from __future__ import annotations

import torch

from gesturecast.model.losses import speed_profile

FPS = 30.0


def _line(speeds_per_frame: list[float]) -> torch.Tensor:
    """One joint moving along x with the given per-frame steps: world positions (1, T, 1, 3)."""
    x = torch.cumsum(torch.tensor([0.0] + speeds_per_frame, dtype=torch.float64), dim=0)
    return torch.stack([x, torch.zeros_like(x), torch.zeros_like(x)], dim=-1)[None, :, None]


def test_same_motion_at_other_times_costs_nothing() -> None:
    target = _line([0.0, 0.0, 2.0, 1.0, 0.0, 3.0])
    shifted = _line([3.0, 0.0, 1.0, 0.0, 2.0, 0.0])  # the same steps in another order
    assert speed_profile(target, target, FPS).item() < 1e-3
    assert speed_profile(shifted, target, FPS).item() < 1e-3


def test_holding_still_costs_the_mean_speed() -> None:
    target = _line([0.0, 0.0, 2.0, 1.0, 0.0, 3.0])
    still = torch.zeros_like(target, requires_grad=True)
    loss = speed_profile(still, target, FPS)
    assert abs(loss.item() - FPS * 1.0) < 1e-2  # mean |step| = 6 / 6 frames = 1 unit, at 30 fps
    loss.backward()
    assert torch.isfinite(still.grad).all()


def test_moving_too_much_costs_the_excess() -> None:
    target = _line([1.0] * 6)
    fast = _line([3.0] * 6)
    assert abs(speed_profile(fast, target, FPS).item() - FPS * 2.0) < 1e-2
