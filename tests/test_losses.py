"""The profile loss terms (speed, acceleration, place, turn) on hand-made motion with known answers."""

from __future__ import annotations

import torch

from gesturecast.model.losses import motion_profiles, pose_profiles, turn_speeds
from gesturecast.model.motion_features import FeatureLayout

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


def test_turn_profile_charges_a_still_head_its_mean_turning_speed() -> None:
    layout = FeatureLayout(num_joints=2)
    raw = torch.zeros(1, 4, layout.dim, dtype=torch.float64)
    head = layout.angular_velocities.start + 3  # joint 1's angular velocity
    raw[0, :, head:head + 2] = torch.tensor([[3.0, 4.0], [0.0, 0.0], [6.0, 8.0], [0.0, 1.0]])
    speeds = turn_speeds(raw, layout)
    assert torch.allclose(speeds[0, :, 1], torch.tensor([5.0, 0.0, 10.0, 1.0], dtype=torch.float64), atol=1e-3)
    assert speeds[0, :, 0].max().item() < 1e-3
    world = torch.zeros(1, 4, 2, 3, dtype=torch.float64)
    _, turn = pose_profiles(world, world, turn_speeds(torch.zeros_like(raw), layout), speeds)
    assert abs(turn.item() - 16.0 / 8) < 1e-2  # (5 + 10 + 1) over 4 frames x 2 joints
