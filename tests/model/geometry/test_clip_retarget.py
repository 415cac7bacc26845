"""Retargeting a clip from one skeleton onto another: the map choice, the identity, a Mixamo rig of other proportions,
an A-posed rest, the real ZEGGS take and Mixamo clip onto the humanoid, and the error for a skeleton no map covers."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

import numpy as np
import pytest

from gesturecast.model.core.errors import InputFileError
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.geometry.clip_retarget import (
    ClipRetargeter,
    covering_retargeter,
    hip_height,
    retarget_clip,
    strip_namespaces,
)
from gesturecast.model.geometry.humanoid import humanoid_skeleton
from gesturecast.model.geometry.retarget import Retargeter
from gesturecast.model.geometry.rotations import quat_apply, quat_from_axis_angle, quat_identity, quat_inv, quat_mul
from gesturecast.model.geometry.skeleton import Motion, Skeleton, forward_kinematics
from gesturecast.model.geometry.skeleton_maps import load_skeleton_map, parse_skeleton_map
from helpers.rigs import as_mixamo

X, Y, Z = np.eye(3)


def _map_name(retargeter: Retargeter | None) -> str | None:
    return None if retargeter is None else Path(retargeter.skeleton_map.where).stem


def _vector_angle_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.sum(u * v, -1)))


def _humanoid_motion(frames: int = 12, seed: int = 0) -> Motion:
    """Random rotations of every humanoid joint (up to about 30 deg) and a wandering, bobbing root."""
    skeleton = humanoid_skeleton()
    rng = np.random.default_rng(seed)
    rotations = quat_from_axis_angle(
        rng.normal(size=(frames, skeleton.num_joints, 3)), rng.uniform(-0.5, 0.5, size=(frames, skeleton.num_joints))
    )
    positions = np.broadcast_to(skeleton.offsets, (frames, skeleton.num_joints, 3)).copy()
    positions[:, 0] += rng.normal(scale=[20.0, 3.0, 20.0], size=(frames, 3))
    return Motion(skeleton, rotations, positions, 30.0)


def test_the_map_chosen_for_each_skeleton(data_dir: Path) -> None:
    assert _map_name(covering_retargeter(humanoid_skeleton())) == "humanoid"
    mixamo = read_bvh(data_dir / "bvh/test_freebvh.bvh").skeleton
    chosen = covering_retargeter(mixamo)
    assert _map_name(chosen) == "mixamo" and chosen.num_bones == 54  # 22 body bones, both eyes, 30 finger bones
    assert _map_name(covering_retargeter(strip_namespaces(mixamo))) == "mixamo"
    assert covering_retargeter(read_bvh(data_dir / "bvh/test_mocapbank.bvh").skeleton) is None


def test_the_zeggs_skeleton_gets_the_zeggs_map_not_the_mixamo_one(zeggs_dir: Path) -> None:
    """ZEGGS has all the joints the (namespace-free) Mixamo map needs too; the map reading more of them wins."""
    assert _map_name(covering_retargeter(read_bvh(zeggs_dir / "067_Speech_2_x_1_0.bvh").skeleton)) == "zeggs"


def test_namespaces_are_stripped_only_when_names_stay_unique() -> None:
    base = humanoid_skeleton()
    named = Skeleton(tuple("ns:" + n for n in base.names), base.parents, base.offsets, base.channels)
    assert strip_namespaces(named).names == base.names
    clash = Skeleton(("a:Hips", "b:Hips"), (-1, 0), np.zeros((2, 3)), (("Xrotation",), ("Xrotation",)))
    assert strip_namespaces(clash) is clash


def test_a_skeleton_onto_itself_is_the_identity() -> None:
    motion = _humanoid_motion()
    retargeter = covering_retargeter(motion.skeleton)
    same = ClipRetargeter(retargeter, retargeter)(motion)
    np.testing.assert_allclose(same.rotations, motion.rotations, atol=1e-12)
    np.testing.assert_allclose(same.positions, motion.positions, atol=1e-9)


@pytest.mark.parametrize("prefix", ["mixamorig:", ""])
def test_a_mixamo_rig_of_other_units_and_proportions_gives_back_the_humanoid_motion(prefix: str) -> None:
    motion = _humanoid_motion()
    back = retarget_clip(as_mixamo(motion, prefix, scale=0.0113), humanoid_skeleton(), "mixamo.bvh")  # metres-ish
    np.testing.assert_allclose(back.rotations, motion.rotations, atol=1e-12)
    np.testing.assert_allclose(back.positions, motion.positions, atol=1e-9)


def test_an_a_posed_rest_is_undone_by_a_directions_map() -> None:
    """A rig at rest in an A-pose (arms 40 deg down, spine bent 10 deg) read by the Mixamo map in mode "directions":
    the T-pose is found from its bone directions, and the humanoid's arms, legs and spine follow the clip's."""
    motion = _humanoid_motion(frames=8, seed=3)
    s = motion.skeleton
    pose = quat_identity((s.num_joints,))
    for name, axis, degrees in (("Spine", X, 10.0), ("LeftUpperArm", Z, -40.0), ("RightUpperArm", Z, 40.0)):
        pose[s.index(name)] = quat_from_axis_angle(axis, np.radians(degrees))
    rest_world, rest_pos = forward_kinematics(pose, s.offsets, s.parents)
    offsets = np.array([rest_pos[j] - (rest_pos[p] if p >= 0 else 0.0) for j, p in enumerate(s.parents)])
    ends = tuple((j, tuple(quat_apply(rest_world[j], np.array(end)))) for j, end in s.end_sites)
    world, _ = motion.world()
    moved = quat_mul(world, quat_inv(rest_world))  # the same world pose, measured from the A-posed rest
    parent_moved = np.concatenate([quat_identity((len(moved), 1)), moved[:, list(s.parents[1:])]], axis=1)
    local = quat_mul(quat_inv(parent_moved), moved)
    aposed = as_mixamo(Motion(Skeleton(s.names, s.parents, offsets, s.channels, ends), local, motion.positions, 30.0))
    text = (files("gesturecast.configs") / "skeletons" / "mixamo.toml").read_text(encoding="utf-8")
    directions = parse_skeleton_map(text.replace('mode = "rest"', 'mode = "directions"'), "mixamo-directions.toml")
    source = Retargeter(strip_namespaces(aposed.skeleton), directions)
    back = ClipRetargeter(source, covering_retargeter(s))(aposed)
    _, want = motion.world()
    _, got = back.world()
    for a, b in (
        ("LeftUpperArm", "LeftLowerArm"),
        ("RightLowerArm", "RightHand"),
        ("Spine", "Chest"),
        ("Chest", "UpperChest"),
        ("LeftUpperLeg", "LeftLowerLeg"),
        ("RightLowerLeg", "RightFoot"),
    ):
        error = _vector_angle_deg(got[:, s.index(b)] - got[:, s.index(a)], want[:, s.index(b)] - want[:, s.index(a)])
        assert error.max() < 1e-6, f"{a}->{b}: {error.max():.3g} deg"
    # the humanoid's neck leans 3.6 and 5.7 deg off vertical at rest, which "directions" straightens on the source
    error = _vector_angle_deg(got[:, s.index("Head")] - got[:, 0], want[:, s.index("Head")] - want[:, 0])
    assert error.max() < 3.0


def test_the_zeggs_take_on_the_humanoid(zeggs_dir: Path) -> None:
    """Bones the two maps read one joint to one joint point the same way; the Hips stand at the humanoid's height."""
    take = read_bvh(zeggs_dir / "067_Speech_2_x_1_0.bvh")
    target = humanoid_skeleton()
    on_humanoid = retarget_clip(take, target, "067.bvh")
    _, got = on_humanoid.world()
    _, want = take.world()
    h, z = target.index, take.skeleton.index
    for a, b, za, zb in (
        ("LeftUpperArm", "LeftLowerArm", "LeftArm", "LeftForeArm"),
        ("RightUpperArm", "RightLowerArm", "RightArm", "RightForeArm"),
        ("LeftUpperLeg", "LeftLowerLeg", "LeftUpLeg", "LeftLeg"),
        ("RightLowerLeg", "RightFoot", "RightLeg", "RightFoot"),
    ):
        error = _vector_angle_deg(got[:, h(b)] - got[:, h(a)], want[:, z(zb)] - want[:, z(za)])
        assert error.max() < 1e-6, f"{a}->{b}: {error.max():.3g} deg"
    ratio = hip_height(covering_retargeter(target)) / hip_height(covering_retargeter(take.skeleton))
    assert ratio == pytest.approx(95.0 / take.skeleton.offsets[0, 1])
    np.testing.assert_allclose(got[:, 0], ratio * want[:, 0], atol=1e-9)


def test_the_real_mixamo_clip_on_the_humanoid(data_dir: Path) -> None:
    """Its rest is a T-pose to within a few degrees, so the humanoid's limbs follow its limbs that closely."""
    clip = read_bvh(data_dir / "bvh/test_freebvh.bvh")
    target = humanoid_skeleton()
    _, got = retarget_clip(clip, target, "test_freebvh.bvh").world()
    _, want = clip.world()
    h, m = target.index, clip.skeleton.index
    for a, b, ma, mb in (
        ("LeftUpperArm", "LeftLowerArm", "mixamorig:LeftArm", "mixamorig:LeftForeArm"),
        ("RightLowerArm", "RightHand", "mixamorig:RightForeArm", "mixamorig:RightHand"),
        ("LeftUpperLeg", "LeftLowerLeg", "mixamorig:LeftUpLeg", "mixamorig:LeftLeg"),
    ):
        error = _vector_angle_deg(got[:, h(b)] - got[:, h(a)], want[:, m(mb)] - want[:, m(ma)])
        assert error.max() < 5.0, f"{a}->{b}: {error.max():.3g} deg"


def test_a_skeleton_no_map_covers_names_the_file_and_the_joints(data_dir: Path) -> None:
    clip = read_bvh(data_dir / "bvh/test_mocapbank.bvh")
    with pytest.raises(InputFileError) as caught:
        retarget_clip(clip, humanoid_skeleton(), data_dir / "bvh/test_mocapbank.bvh")
    message = str(caught.value)
    assert "\n" not in message and message.startswith(str(data_dir / "bvh/test_mocapbank.bvh"))
    assert "lacks joints the model needs: Spine, UpperChest" in message and "no skeleton map covers it" in message


def test_the_shipped_mixamo_map_reads_the_real_clip(data_dir: Path) -> None:
    clip = read_bvh(data_dir / "bvh/test_freebvh.bvh")
    retargeter = Retargeter(strip_namespaces(clip.skeleton), load_skeleton_map("mixamo"))
    rotations, hips = retargeter.retarget(clip.rotations, clip.positions[:, 0])
    assert np.isfinite(rotations).all() and np.allclose(hips, 0.01 * clip.positions[:, 0])
