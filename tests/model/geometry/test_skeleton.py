"""Skeleton/Motion: FK on both backends, exact joint selection and restoration, resampling."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation, Slerp

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.geometry.rotations import quat_to_matrix
from gesturecast.model.geometry.skeleton import (
    END_PATTERNS,
    FINGER_PATTERNS,
    Motion,
    Skeleton,
    drop_joints_matching,
    forward_kinematics,
    forward_kinematics_matrices,
    joints_matching,
    resample,
    restore_joints,
    select_joints,
)


@pytest.fixture(scope="module")
def mixamo(data_dir: Path) -> Motion:
    """A real Mixamo clip: 55 joints incl. 30 finger joints, eyes and a HeadTop_End leaf, 69 frames."""
    return read_bvh(data_dir / "bvh/test_freebvh.bvh")


def _random_motion(frames: int = 7, fps: float = 60.0, seed: int = 0) -> Motion:
    """A small branching skeleton (root with positions, a chain, a branch) with random rotations."""
    rng = np.random.default_rng(seed)
    rot = ("Zrotation", "Yrotation", "Xrotation")
    skeleton = Skeleton(
        names=("hips", "spine", "chest", "neck", "arm", "hand", "tip"),
        parents=(-1, 0, 1, 2, 2, 4, 5),
        offsets=rng.normal(size=(7, 3)) * 10,
        channels=(("Xposition", "Yposition", "Zposition") + rot,) + (rot,) * 6,
        end_sites=((3, (0.0, 5.0, 0.0)), (6, (1.0, 0.0, 0.0))),
    )
    rotations = Rotation.random(frames * 7, random_state=seed).as_quat()[:, [3, 0, 1, 2]].reshape(frames, 7, 4)
    positions = np.broadcast_to(skeleton.offsets, (frames, 7, 3)).copy()
    positions[:, 0] = rng.normal(size=(frames, 3)) * 50
    return Motion(skeleton, rotations, positions, fps)


def _world_of(motion: Motion, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    rot, pos = motion.world()
    index = [motion.skeleton.index(n) for n in names]
    return quat_to_matrix(rot[:, index]), pos[:, index]


def test_fk_numpy_equals_torch_and_is_differentiable() -> None:
    motion = _random_motion()
    rot_np, pos_np = forward_kinematics(motion.rotations, motion.positions, motion.skeleton.parents)
    rotations = torch.tensor(motion.rotations[None].repeat(3, 0), requires_grad=True)
    positions = torch.tensor(motion.positions[None].repeat(3, 0), requires_grad=True)
    rot_t, pos_t = forward_kinematics(rotations, positions, motion.skeleton.parents)
    assert rot_t.shape == (3, 7, 7, 4) and pos_t.shape == (3, 7, 7, 3)
    np.testing.assert_allclose(rot_t[1].detach().numpy(), rot_np, atol=1e-12)
    np.testing.assert_allclose(pos_t[2].detach().numpy(), pos_np, atol=1e-10)
    (pos_t.square().sum() + rot_t.sum()).backward()
    assert torch.isfinite(rotations.grad).all() and rotations.grad.abs().sum() > 0
    assert torch.isfinite(positions.grad).all() and positions.grad.abs().sum() > 0


def test_matrix_fk_equals_quaternion_fk_in_numpy_and_torch() -> None:
    motion = _random_motion()
    parents = motion.skeleton.parents
    world_rot, world_pos = forward_kinematics(motion.rotations, motion.positions, parents)
    matrices, positions = forward_kinematics_matrices(quat_to_matrix(motion.rotations), motion.positions, parents)
    assert matrices.shape == motion.rotations.shape[:-1] + (3, 3)
    np.testing.assert_allclose(matrices, quat_to_matrix(world_rot), atol=1e-12)
    np.testing.assert_allclose(positions, world_pos, atol=1e-10)
    torch_matrices, torch_positions = forward_kinematics_matrices(
        torch.tensor(quat_to_matrix(motion.rotations)), torch.tensor(motion.positions), parents
    )
    np.testing.assert_allclose(torch_matrices.numpy(), matrices, atol=1e-12)
    np.testing.assert_allclose(torch_positions.numpy(), positions, atol=1e-10)


def test_fk_chain_by_hand() -> None:
    rot_z90 = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    rotations = np.stack([rot_z90, rot_z90, [1.0, 0, 0, 0]])
    positions = np.array([[1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0]])
    _, world = forward_kinematics(rotations, positions, (-1, 0, 1))
    np.testing.assert_allclose(world, [[1, 0, 0], [1, 1, 0], [0, 1, 0]], atol=1e-12)


def test_skeleton_dict_round_trip_through_weights_only_checkpoint() -> None:
    skeleton = _random_motion().skeleton
    buffer = io.BytesIO()
    torch.save({"skeleton": skeleton.to_dict()}, buffer)
    buffer.seek(0)
    loaded = Skeleton.from_dict(torch.load(buffer, weights_only=True)["skeleton"])
    assert loaded == skeleton and loaded.children(2) == (3, 4) and loaded.children(-1) == (0,)


def test_skeleton_errors() -> None:
    skeleton = _random_motion().skeleton
    with pytest.raises(GesturecastError, match="no joint 'Spine'.*spine"):
        skeleton.index("Spine")
    with pytest.raises(GesturecastError, match="parent"):
        Skeleton(("a", "b"), (1, -1), np.zeros((2, 3)), ((), ()))
    with pytest.raises(GesturecastError, match="invalid skeleton"):
        Skeleton.from_dict({"names": ["a"]})


def test_select_joints_dropping_leaves_is_exact(mixamo: Motion) -> None:
    subset = drop_joints_matching(mixamo, FINGER_PATTERNS + END_PATTERNS)
    dropped = set(mixamo.skeleton.names) - set(subset.skeleton.names)
    assert len(dropped) == 55 - subset.skeleton.num_joints and not any(n.endswith("End") for n in subset.skeleton.names)
    assert "mixamorig:RightHandThumb1" in dropped and "mixamorig:RightHand" in subset.skeleton.names
    original = mixamo.skeleton
    assert subset.skeleton.channels == tuple(original.channels[original.index(n)] for n in subset.skeleton.names)
    for want, got in zip(_world_of(mixamo, subset.skeleton.names), _world_of(subset, subset.skeleton.names)):
        np.testing.assert_allclose(got, want, atol=1e-9)
    leaves = {subset.skeleton.names[j] for j, _ in subset.skeleton.end_sites}
    ends = ("LeftEye", "RightEye", "RightHand", "LeftHand", "RightToeBase", "LeftToeBase")
    assert {f"mixamorig:{n}" for n in ends} <= leaves


def test_select_joints_dropping_middle_and_root_is_exact() -> None:
    motion = _random_motion()
    keep = ("spine", "neck", "arm", "tip")
    subset = select_joints(motion, keep)
    assert subset.skeleton.parents == (-1, 0, 0, 2)
    for want, got in zip(_world_of(motion, keep), _world_of(subset, keep)):
        np.testing.assert_allclose(got, want, atol=1e-9)
    assert subset.skeleton.has_positions(0) and subset.skeleton.has_positions(1)
    np.testing.assert_allclose(subset.skeleton.offsets[1], motion.skeleton.offsets[[2, 3]].sum(0))


def test_restore_joints_after_dropping_leaves_is_exact(mixamo: Motion) -> None:
    short = Motion(mixamo.skeleton, mixamo.rotations[:50], mixamo.positions[:50], mixamo.fps)
    subset = drop_joints_matching(short, FINGER_PATTERNS + END_PATTERNS)
    full = restore_joints(subset, mixamo.skeleton)
    assert full.skeleton is mixamo.skeleton
    for want, got in zip(_world_of(short, subset.skeleton.names), _world_of(full, subset.skeleton.names)):
        np.testing.assert_allclose(got, want, atol=1e-9)
    thumb = mixamo.skeleton.index("mixamorig:LeftHandThumb2")
    np.testing.assert_allclose(np.abs(full.rotations[:, thumb, 0]), 1.0)
    np.testing.assert_allclose(full.positions[:, thumb], np.broadcast_to(mixamo.skeleton.offsets[thumb], (50, 3)))


def test_restore_joints_after_dropping_a_rest_middle_joint() -> None:
    motion = _random_motion()
    motion.rotations[:, 1] = [1.0, 0, 0, 0]
    keep = ("hips", "chest", "neck", "arm", "hand", "tip")
    full = restore_joints(select_joints(motion, keep), motion.skeleton)
    np.testing.assert_allclose(full.positions, motion.positions, atol=1e-9)
    np.testing.assert_allclose(quat_to_matrix(full.rotations), quat_to_matrix(motion.rotations), atol=1e-9)


def test_joint_patterns(mixamo: Motion) -> None:
    arm = ("mixamorig:LeftArm", "mixamorig:LeftForeArm")
    assert joints_matching(mixamo.skeleton, ["re:mixamorig:Left(Arm|ForeArm)"]) == arm
    assert len(joints_matching(mixamo.skeleton, FINGER_PATTERNS)) == 30
    with pytest.raises(GesturecastError, match="invalid joint pattern"):
        joints_matching(mixamo.skeleton, ["re:("])


def test_resample_integer_ratio_is_exact_subsampling() -> None:
    motion = _random_motion(frames=9, fps=60.0)
    half = resample(motion, 30.0)
    assert half.fps == 30.0 and half.num_frames == 5
    np.testing.assert_array_equal(half.rotations, motion.rotations[::2])
    np.testing.assert_array_equal(half.positions, motion.positions[::2])


def test_resample_non_integer_ratio_matches_scipy_slerp() -> None:
    motion = _random_motion(frames=11, fps=30.0)
    out = resample(motion, 24.0)
    assert out.num_frames == 9 and out.fps == 24.0
    times_in, times_out = np.arange(11) / 30.0, np.arange(9) / 24.0
    for j in (0, 3):
        slerp = Slerp(times_in, Rotation.from_quat(motion.rotations[:, j][:, [1, 2, 3, 0]]))
        np.testing.assert_allclose(quat_to_matrix(out.rotations[:, j]), slerp(times_out).as_matrix(), atol=1e-9)
    expected = np.stack([np.interp(times_out, times_in, motion.positions[:, 0, a]) for a in range(3)], axis=1)
    np.testing.assert_allclose(out.positions[:, 0], expected, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(out.rotations, axis=-1), 1.0, atol=1e-12)


def test_resample_up_and_down_returns_the_original() -> None:
    motion = _random_motion(frames=6, fps=30.0)
    back = resample(resample(motion, 60.0), 30.0)
    np.testing.assert_allclose(quat_to_matrix(back.rotations), quat_to_matrix(motion.rotations), atol=1e-12)
    np.testing.assert_allclose(back.positions, motion.positions, atol=1e-12)
