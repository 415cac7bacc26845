"""Pose features: exact round trip on real mocap clips, invariance to placement, torch decoding, Normalizer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.motion_decoding import features_to_motion, features_to_world
from gesturecast.model.features.motion_features import (
    FeatureLayout,
    Normalizer,
    motion_to_features,
    pick_root_joint,
    rest_pose,
    root_trajectory,
)
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.geometry.rotations import quat_apply, quat_from_axis_angle, quat_inv, quat_mul
from gesturecast.model.geometry.skeleton import END_PATTERNS, FINGER_PATTERNS, Motion, Skeleton, drop_joints_matching


@pytest.fixture(scope="module")
def mocap(data_dir: Path) -> Motion:
    """The Mixamo clip, fingers and HeadTop_End dropped: 24 joints, 69 frames, root mixamorig:Spine2."""
    motion = read_bvh(data_dir / "bvh/test_freebvh.bvh")
    return drop_joints_matching(motion, FINGER_PATTERNS + END_PATTERNS)


def _moved(motion: Motion, yaw: float, shift: np.ndarray) -> Motion:
    """The same motion turned by `yaw` about +Y and shifted on the ground."""
    turn = quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), yaw)
    rotations, positions = motion.rotations.copy(), motion.positions.copy()
    rotations[:, 0] = quat_mul(turn, rotations[:, 0])
    positions[:, 0] = quat_apply(turn, positions[:, 0]) + shift
    return Motion(motion.skeleton, rotations, positions, motion.fps)


@pytest.mark.parametrize(
    ("name", "frames", "root"),
    [("bvh/test_freebvh.bvh", 69, "mixamorig:Spine2"), ("bvh/test_mocapbank.bvh", 455, "Chest2")],
)
def test_real_clip_round_trip_within_half_a_centimetre(data_dir: Path, name: str, frames: int, root: str) -> None:
    motion = drop_joints_matching(read_bvh(data_dir / name), FINGER_PATTERNS + END_PATTERNS)
    features, layout = motion_to_features(motion)
    assert features.shape == (frames, layout.dim) and layout.num_joints == motion.skeleton.num_joints
    assert layout.root_joint == root and np.isfinite(features).all()
    root_rot, root_pos = root_trajectory(motion, layout.root_joint, layout.forward_axis)
    initial = (root_rot[0], root_pos[0])
    expected = motion.world()[1]
    _, world = features_to_world(features, layout, motion.skeleton, motion.fps, initial)
    assert np.abs(world - expected).max() < 0.5
    decoded = features_to_motion(features, layout, motion.skeleton, motion.fps, initial)
    np.testing.assert_allclose(decoded.world()[1], expected, atol=1e-6)
    batch = torch.tensor(features, dtype=torch.float32).expand(2, -1, -1)
    _, world_t = features_to_world(batch, layout, motion.skeleton, motion.fps, (torch.tensor(initial[0]), initial[1]))
    assert world_t.shape == (2, frames, layout.num_joints, 3) and world_t.dtype == torch.float32
    assert np.abs(world_t[1].double().numpy() - expected).max() < 0.5


def test_root_is_ground_projection_of_spine2_facing_forward(mocap: Motion) -> None:
    root_rot, root_pos = root_trajectory(mocap, "mixamorig:Spine2")
    spine = mocap.world()[1][:, mocap.skeleton.index("mixamorig:Spine2")]
    np.testing.assert_allclose(root_pos[:, [0, 2]], spine[:, [0, 2]])
    assert np.all(root_pos[:, 1] == 0.0)
    np.testing.assert_allclose(root_rot[:, [1, 3]], 0.0, atol=1e-12)
    left, right = (mocap.world()[1][:, mocap.skeleton.index(f"mixamorig:{side}Shoulder")] for side in ("Left", "Right"))
    body_forward = np.cross(left - right, [0.0, 1.0, 0.0])
    body_forward /= np.linalg.norm(body_forward, axis=1, keepdims=True)
    assert np.mean(np.sum(quat_apply(root_rot, np.array([0.0, 0.0, 1.0])) * body_forward, axis=1)) > 0.95


def test_features_invariant_to_placement(mocap: Motion) -> None:
    short = Motion(mocap.skeleton, mocap.rotations[:40], mocap.positions[:40], mocap.fps)
    features, _ = motion_to_features(short)
    moved, _ = motion_to_features(_moved(short, 2.0, np.array([130.0, 0.0, -75.0])))
    np.testing.assert_allclose(moved, features, atol=1e-9)


def test_velocity_features_are_finite_differences(mocap: Motion) -> None:
    features, layout = motion_to_features(Motion(mocap.skeleton, mocap.rotations[:30], mocap.positions[:30], mocap.fps))
    positions, velocities = features[:, layout.positions], features[:, layout.velocities]
    np.testing.assert_allclose(velocities[1:], np.diff(positions, axis=0) * mocap.fps, atol=1e-9)
    for group in (layout.velocities, layout.angular_velocities, layout.root_velocity, layout.root_angular_velocity):
        np.testing.assert_array_equal(features[0, group], features[1, group])
    np.testing.assert_allclose(features[:, layout.root_angular_velocity][:, [0, 2]], 0.0, atol=1e-12)
    assert np.abs(features[:, layout.angular_velocities]).max() > 0.1


def test_root_space_and_default_initial_root(mocap: Motion) -> None:
    short = Motion(mocap.skeleton, mocap.rotations[:60], mocap.positions[:60], mocap.fps)
    features, layout = motion_to_features(short)
    root_rot, root_pos = root_trajectory(short)
    world = short.world()[1]
    inverse = quat_inv(root_rot)[:, None]
    _, in_root = features_to_world(features, layout, short.skeleton, short.fps, root_space=True)
    np.testing.assert_allclose(in_root, quat_apply(inverse, world - root_pos[:, None]), atol=1e-9)
    _, from_origin = features_to_world(features, layout, short.skeleton, short.fps)
    np.testing.assert_allclose(from_origin, quat_apply(inverse[:1], world - root_pos[0]), atol=1e-9)


def test_torch_decoding_is_differentiable(mocap: Motion) -> None:
    features, layout = motion_to_features(Motion(mocap.skeleton, mocap.rotations[:16], mocap.positions[:16], mocap.fps))
    x = torch.tensor(features[None], requires_grad=True)
    _, world = features_to_world(x, layout, mocap.skeleton, mocap.fps)
    world.square().mean().backward()
    assert torch.isfinite(x.grad).all()
    assert x.grad[..., layout.rotations].abs().sum() > 0 and x.grad[..., layout.root_velocity].abs().sum() > 0


def test_layout_slices_tile_the_vector() -> None:
    layout = FeatureLayout(5)
    groups = [
        layout.positions,
        layout.rotations,
        layout.velocities,
        layout.angular_velocities,
        layout.root_velocity,
        layout.root_angular_velocity,
    ]
    covered = np.concatenate([np.arange(layout.dim)[g] for g in groups])
    np.testing.assert_array_equal(covered, np.arange(layout.dim))
    assert layout.dim == 81 and FeatureLayout.from_dict(layout.to_dict()) == layout
    assert layout.joints(np.zeros((2, 3, 81)), layout.rotations).shape == (2, 3, 5, 6)


def test_pick_root_joint(data_dir: Path, mocap: Motion) -> None:
    s = mocap.skeleton
    names = tuple(n.removeprefix("mixamorig:") for n in s.names)
    plain = Skeleton(names, s.parents, s.offsets, s.channels, s.end_sites)
    assert pick_root_joint(plain) == "Spine2"
    assert pick_root_joint(read_bvh(data_dir / "bvh/test_freebvh.bvh").skeleton) == "mixamorig:Spine2"
    assert pick_root_joint(read_bvh(data_dir / "bvh/test_mocapbank.bvh").skeleton) == "Chest2"
    with pytest.raises(GesturecastError, match="no joint 'Spine9'"):
        pick_root_joint(mocap.skeleton, "Spine9")
    with pytest.raises(GesturecastError, match="up axis"):
        motion_to_features(mocap, forward_axis="+y")
    with pytest.raises(GesturecastError, match="unknown axis"):
        motion_to_features(mocap, forward_axis="forward")


def test_normalizer_round_trip_and_floor() -> None:
    rng = np.random.default_rng(1)
    data = rng.normal(size=(4, 50, 6)) * [1.0, 10.0, 0.1, 1.0, 1.0, 1.0] + [0, 5, 0, 0, 0, 0]
    data[..., 3] = 7.0
    data[..., 4] = 7.0 + rng.normal(size=(4, 50)) * 1e-6
    norm = Normalizer.from_data(torch.tensor(data), floor=1e-3)
    assert norm.std[3] == 1e-3 and norm.std[4] == 1e-3 and norm.std[1] == pytest.approx(10.0, rel=0.1)
    z = norm.apply(data)
    np.testing.assert_allclose(z.reshape(-1, 6).mean(0), 0.0, atol=1e-9)
    np.testing.assert_allclose(z.reshape(-1, 6)[:, :3].std(0), 1.0, atol=1e-9)
    np.testing.assert_allclose(norm.invert(z), data, atol=1e-12)
    zt = norm.apply(torch.tensor(data, dtype=torch.float32))
    assert zt.dtype == torch.float32
    np.testing.assert_allclose(norm.invert(zt).numpy(), data, atol=1e-4)
    assert norm.apply(data.astype(np.float32)).dtype == np.float32
    again = Normalizer.from_dict(norm.to_dict())
    np.testing.assert_array_equal(again.mean, norm.mean)
    np.testing.assert_array_equal(again.std, norm.std)
    with pytest.raises(GesturecastError):
        Normalizer(np.zeros(3), np.zeros(3))


def test_rest_pose_is_a_still_frame_near_the_median_with_zero_velocities() -> None:
    layout = FeatureLayout(num_joints=4)
    rng = np.random.default_rng(0)
    moving = rng.normal(0.0, 1.0, (900, layout.dim))
    moving[:, layout.velocities] = rng.normal(0.0, 50.0, (900, 12))
    still = np.tile(rng.normal(0.0, 1.0, layout.dim), (100, 1)) + rng.normal(0.0, 0.01, (100, layout.dim))
    still[:, layout.velocities] = rng.normal(0.0, 0.1, (100, 12))
    still[7, : 3 * 4] = np.median(still[:, : 3 * 4], axis=0)  # the still frame nearest the median
    frames = rng.permutation(np.concatenate([moving, still]))
    pose = rest_pose(frames, layout)
    assert np.any(np.all(np.isclose(frames[:, layout.rotations], pose[layout.rotations]), axis=1))  # a real frame
    assert np.abs(pose[layout.positions] - still[7, : 3 * 4]).max() < 0.02
    for block in (layout.velocities, layout.angular_velocities, layout.root_velocity, layout.root_angular_velocity):
        assert np.all(pose[block] == 0.0)
    with pytest.raises(GesturecastError, match="rest pose"):
        rest_pose(frames[:, :-1], layout)
