"""Retargeting to normalized humanoid bones: identity T-poses, known poses, merged chains, real mocap and ZEGGS."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

import numpy as np
import pytest

from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.core.humanoid_bones import HUMAN_BODY_BONES, HUMANOID_TREE
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.geometry.humanoid import humanoid_skeleton
from gesturecast.model.geometry.retarget import Retargeter
from gesturecast.model.geometry.rotations import quat_apply, quat_from_axis_angle, quat_identity, quat_inv, quat_mul
from gesturecast.model.geometry.skeleton import (
    END_PATTERNS,
    FINGER_PATTERNS,
    Motion,
    Skeleton,
    drop_joints_matching,
    forward_kinematics,
)
from gesturecast.model.geometry.skeleton_maps import load_skeleton_map, parse_skeleton_map, shipped_skeleton_maps

X, Y, Z = np.eye(3)


def _rot(axis: np.ndarray, degrees: float) -> np.ndarray:
    return quat_from_axis_angle(axis, np.radians(degrees))


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between unit quaternions (sign-insensitive), degrees."""
    d = quat_mul(quat_inv(a), b)
    return np.degrees(2.0 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.abs(d[..., 0])))


def _vector_angle_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.sum(u * v, -1)))


def _shipped_text(name: str) -> str:
    return (files("gesturecast.configs") / "skeletons" / f"{name}.toml").read_text(encoding="utf-8")


def _random_unit_quats(rng: np.random.Generator, shape: tuple[int, ...], spread: float = 0.4) -> np.ndarray:
    return quat_from_axis_angle(rng.normal(size=shape + (3,)), rng.uniform(-spread, spread, size=shape))


def _identity_except(retargeter: Retargeter, rotations: np.ndarray, expected: dict[str, np.ndarray]) -> None:
    """Assert each named bone has its expected rotation and every other bone is identity (to 1e-9 deg)."""
    for h, bone in enumerate(retargeter.bone_names):
        want = expected.get(bone, np.array([1.0, 0.0, 0.0, 0.0]))
        assert _angle_deg(rotations[h], want) < 1e-6, f"{bone}: {rotations[h]} != {want}"


def _pose_skeleton(base: Skeleton, pose: np.ndarray) -> Skeleton:
    """A skeleton whose zero pose is `base` posed by local rotations `pose` (e.g. an A-pose)."""
    world_rot, world_pos = forward_kinematics(pose, base.offsets, base.parents)
    offsets = np.array([world_pos[j] - (world_pos[p] if p >= 0 else 0.0) for j, p in enumerate(base.parents)])
    ends = tuple((j, tuple(quat_apply(world_rot[j], np.array(off)))) for j, off in base.end_sites)
    return Skeleton(base.names, base.parents, offsets, base.channels, ends, base.units, base.up_axis)


def _apose_local() -> tuple[Skeleton, np.ndarray]:
    """Humanoid local rotations that lean the spine 10 deg forward and drop both arms 45 deg (an A-pose)."""
    skeleton = humanoid_skeleton()
    pose = quat_identity((skeleton.num_joints,))
    pose[skeleton.index("Spine")] = _rot(X, 10.0)
    pose[skeleton.index("LeftUpperArm")] = _rot(Z, -45.0)
    pose[skeleton.index("RightUpperArm")] = _rot(Z, 45.0)
    return skeleton, pose


def _zeggs_named(clip: Motion) -> Motion:
    """A Mixamo clip in the ZEGGS joint names and spine layout the shipped zeggs map reads: `mixamorig:` dropped,
    and Spine3 and Neck1 (identity rotations) inserted halfway along Spine2->Neck and Neck->Head."""
    s = clip.skeleton
    names = [n.removeprefix("mixamorig:") for n in s.names]
    split = {"Spine2": ("Spine3", "Neck"), "Neck": ("Neck1", "Head")}  # joint: (inserted child, the bone it halves)
    rows: list[tuple[str, int, np.ndarray, tuple[str, ...], int | None]] = []  # name, parent, offset, channels, source
    at: dict[int, int] = {}
    for j, name in enumerate(names):
        parent, offset = (-1 if s.parents[j] < 0 else at[s.parents[j]]), s.offsets[j].copy()
        if parent >= 0 and names[s.parents[j]] in split:  # hang it from the inserted joint, which took half a bone
            parent += 1
            offset -= 0.5 * s.offsets[names.index(split[names[s.parents[j]]][1])]
        at[j] = len(rows)
        rows.append((name, parent, offset, s.channels[j], j))
        if name in split:
            half = 0.5 * s.offsets[names.index(split[name][1])]
            rows.append((split[name][0], at[j], half, ("Zrotation", "Yrotation", "Xrotation"), None))
    skeleton = Skeleton(
        tuple(r[0] for r in rows),
        tuple(r[1] for r in rows),
        np.array([r[2] for r in rows]),
        tuple(r[3] for r in rows),
        tuple((at[j], end) for j, end in s.end_sites),
        s.units,
        s.up_axis,
    )
    frames = clip.num_frames
    rotations = np.stack([quat_identity((frames,)) if r[4] is None else clip.rotations[:, r[4]] for r in rows], axis=1)
    positions = np.broadcast_to(skeleton.offsets, (frames, len(rows), 3)).copy()
    positions[:, 0] = clip.positions[:, 0]
    return Motion(skeleton, rotations, positions, clip.fps)


@pytest.fixture(scope="module")
def zeggs(zeggs_dir: Path) -> Motion:
    """The real ZEGGS take, for the checks of the shipped zeggs map against the data it was made on."""
    return read_bvh(zeggs_dir / "067_Speech_2_x_1_0.bvh")


@pytest.fixture(scope="module")
def zeggs_retargeter(zeggs) -> Retargeter:
    return Retargeter(zeggs.skeleton, load_skeleton_map("zeggs"))


@pytest.fixture(scope="module")
def named(data_dir: Path) -> Motion:
    """The real Mixamo clip (69 frames, 30 finger joints) in ZEGGS joint names: see _zeggs_named."""
    return _zeggs_named(read_bvh(data_dir / "bvh/test_freebvh.bvh"))


@pytest.fixture(scope="module")
def named_retargeter(named) -> Retargeter:
    return Retargeter(named.skeleton, load_skeleton_map("zeggs"))


@pytest.fixture(scope="module")
def humanoid_retargeter() -> Retargeter:
    return Retargeter(humanoid_skeleton(), load_skeleton_map("humanoid"))


def test_humanoid_tree_is_unity_hierarchy_of_all_55_bones() -> None:
    names = [bone for bone, _ in HUMANOID_TREE]
    assert sorted(names) == sorted(HUMAN_BODY_BONES) and len(names) == 55
    for i, (_, parent) in enumerate(HUMANOID_TREE):
        assert parent is None or names.index(parent) < i
    parent = dict(HUMANOID_TREE)
    assert parent["LeftShoulder"] == "UpperChest" and parent["LeftIndexProximal"] == "LeftHand"


def test_shipped_maps_name_only_human_body_bones() -> None:
    assert {"zeggs", "humanoid", "mixamo"} <= set(shipped_skeleton_maps())
    for name in ("zeggs", "humanoid", "mixamo"):
        skeleton_map = load_skeleton_map(name)
        bones = [bone for bone, _ in skeleton_map.bones + skeleton_map.optional_bones]
        assert bones and set(bones) <= set(HUMAN_BODY_BONES)
        assert skeleton_map.scale == pytest.approx(0.01)


def test_humanoid_map_is_identity(humanoid_retargeter: Retargeter) -> None:
    skeleton = humanoid_skeleton()
    r = humanoid_retargeter
    assert r.bone_names == tuple(b for b, _ in HUMANOID_TREE if b in skeleton.names)
    rest, hips = r.retarget(quat_identity((skeleton.num_joints,)), np.array([0.0, 95.0, 0.0]))
    _identity_except(r, rest, {})
    np.testing.assert_allclose(hips, [0.0, 0.95, 0.0])
    pose = _random_unit_quats(np.random.default_rng(0), (skeleton.num_joints,))
    rotations, _ = r.retarget(pose, np.zeros(3))
    order = [skeleton.index(b) for b in r.bone_names]
    np.testing.assert_allclose(rotations, pose[order], atol=1e-12)
    np.testing.assert_allclose(r.rest_positions, 0.01 * skeleton.offsets[order], atol=1e-12)
    assert r.bone_parents == tuple(-1 if p < 0 else order.index(p) for p in (skeleton.parents[j] for j in order))


def test_the_zeggs_map_on_the_real_take(zeggs, zeggs_retargeter: Retargeter) -> None:
    """The shipped ZEGGS map on the real take's skeleton: its rest is a T-pose that reads as identity, and
    humanoid FK of the retargeted take reproduces the take's bone directions."""
    _zeggs_rest_is_a_tpose_and_reads_as_identity(zeggs, zeggs_retargeter)
    _humanoid_fk_reproduces_zeggs_bone_directions(zeggs, zeggs_retargeter)


def _zeggs_rest_is_a_tpose_and_reads_as_identity(zeggs, zeggs_retargeter: Retargeter) -> None:
    skeleton = zeggs.skeleton
    rotations, hips = zeggs_retargeter.retarget(quat_identity((skeleton.num_joints,)), skeleton.offsets[0])
    assert zeggs_retargeter.num_bones == 52  # 22 body bones + 30 fingers (no eyes, jaw)
    _identity_except(zeggs_retargeter, rotations, {})
    np.testing.assert_allclose(hips, 0.01 * skeleton.offsets[0])
    # The data check behind mode = "rest": a T-pose derived from bone directions is within 2 degrees of it.
    text = _shipped_text("zeggs").replace('mode = "rest"', 'mode = "directions"')
    derived = Retargeter(skeleton, parse_skeleton_map(text, "zeggs-directions.toml"))
    derived_world, _ = forward_kinematics(derived.tpose_rotations, skeleton.offsets, skeleton.parents)
    assert 0.1 < _angle_deg(derived_world, quat_identity((skeleton.num_joints,))).max() < 2.0
    _identity_except(derived, derived.retarget(derived.tpose_rotations, skeleton.offsets[0])[0], {})


def test_known_poses_through_the_zeggs_map(named, named_retargeter: Retargeter) -> None:
    skeleton, r = named.skeleton, named_retargeter
    root = skeleton.offsets[0]

    def pose(**joints: np.ndarray) -> np.ndarray:
        local = quat_identity((skeleton.num_joints,))
        for name, q in joints.items():
            local[skeleton.index(name)] = q
        return r.retarget(local, root)[0]

    arm_down = _rot(Z, -90.0)  # the left arm points along +X: -90 deg about Z turns it down
    _identity_except(r, pose(LeftArm=arm_down), {"LeftUpperArm": arm_down})
    _identity_except(r, pose(RightArm=_rot(Z, 90.0)), {"RightUpperArm": _rot(Z, 90.0)})
    elbow = _rot(Y, 70.0)
    _identity_except(r, pose(LeftArm=arm_down, LeftForeArm=elbow), {"LeftUpperArm": arm_down, "LeftLowerArm": elbow})
    _identity_except(r, pose(Spine=_rot(X, 10.0), Spine1=_rot(X, 10.0)), {"Spine": _rot(X, 20.0)})
    spine_bend = {"Spine": _rot(X, 10.0), "Chest": _rot(X, 10.0)}
    _identity_except(r, pose(Spine1=_rot(X, 10.0), Spine2=_rot(X, 10.0)), spine_bend)
    _identity_except(r, pose(Neck=_rot(Y, 15.0), Neck1=_rot(Y, 15.0)), {"Neck": _rot(Y, 30.0)})
    _identity_except(r, pose(Hips=_rot(Y, 90.0)), {"Hips": _rot(Y, 90.0)})


def test_merged_chain_takes_the_last_joints_rotation(named) -> None:
    text = _shipped_text("zeggs").replace(
        'Spine = ["Spine", "Spine1"]\nChest = "Spine2"', 'Spine = "Spine"\nChest = ["Spine1", "Spine2"]'
    )
    r = Retargeter(named.skeleton, parse_skeleton_map(text, "chest-merge.toml"))
    local = quat_identity((named.skeleton.num_joints,))
    for name in ("Spine1", "Spine2"):
        local[named.skeleton.index(name)] = _rot(X, 10.0)
    _identity_except(r, r.retarget(local, named.skeleton.offsets[0])[0], {"Chest": _rot(X, 20.0)})
    # the merged Chest spans Spine1 -> Spine3: UpperChest sits at Spine2's plus Spine3's rest offsets
    offsets = named.skeleton.offsets
    upper = r.bone_names.index("UpperChest")
    np.testing.assert_allclose(
        r.rest_positions[upper],
        0.01 * (offsets[named.skeleton.index("Spine2")] + offsets[named.skeleton.index("Spine3")]),
        atol=1e-12,
    )


def test_matches_world_delta_definition_over_real_mocap(named, named_retargeter: Retargeter) -> None:
    r, skeleton = named_retargeter, named.skeleton
    rotations, hips = r.retarget(named.rotations, named.positions[:, 0])
    world, _ = forward_kinematics(named.rotations, named.positions, skeleton.parents)
    chains = dict(r.skeleton_map.bones + r.skeleton_map.optional_bones)
    last = [skeleton.index(chains[b][-1]) for b in r.bone_names]
    delta = world[:, last]  # the rest is a T-pose with identity world rotations: D(b) = W(j)
    parent_delta = np.where(np.array(r.bone_parents)[:, None] < 0, quat_identity((1,)), delta[:, list(r.bone_parents)])
    expected = quat_mul(quat_inv(parent_delta), delta)
    assert _angle_deg(rotations, expected).max() < 1e-5
    np.testing.assert_allclose(hips, 0.01 * named.positions[:, 0], atol=1e-12)


def _humanoid_fk_reproduces_zeggs_bone_directions(zeggs, zeggs_retargeter: Retargeter) -> None:
    r, skeleton = zeggs_retargeter, zeggs.skeleton
    rotations, hips = r.retarget(zeggs.rotations, zeggs.positions[:, 0])
    offsets = np.broadcast_to(r.rest_positions, rotations.shape[:-1] + (3,)).copy()
    offsets[:, 0] = hips
    h_rot, h_pos = forward_kinematics(rotations, offsets, r.bone_parents)
    _, s_pos = forward_kinematics(zeggs.rotations, zeggs.positions, skeleton.parents)
    h, j = r.bone_names.index, skeleton.index
    np.testing.assert_allclose(h_pos[:, h("Hips")], 0.01 * s_pos[:, j("Hips")], atol=1e-12)
    # The shipped map merges Spine+Spine1 and Neck+Neck1: those two bones' first segments are approximate.
    exact = [
        ("LeftUpperArm", "LeftLowerArm", "LeftArm", "LeftForeArm"),
        ("LeftLowerArm", "LeftHand", "LeftForeArm", "LeftHand"),
        ("RightUpperArm", "RightLowerArm", "RightArm", "RightForeArm"),
        ("RightLowerArm", "RightHand", "RightForeArm", "RightHand"),
        ("LeftHand", "LeftMiddleProximal", "LeftHand", "LeftHandMiddle1"),
        ("LeftUpperLeg", "LeftLowerLeg", "LeftUpLeg", "LeftLeg"),
        ("RightLowerLeg", "RightFoot", "RightLeg", "RightFoot"),
        ("LeftFoot", "LeftToes", "LeftFoot", "LeftToeBase"),
        ("Chest", "UpperChest", "Spine2", "Spine3"),
        ("UpperChest", "Neck", "Spine3", "Neck"),
        ("UpperChest", "LeftShoulder", "Spine3", "LeftShoulder"),
    ]
    merged = [("Spine", "Chest", "Spine", "Spine2"), ("Neck", "Head", "Neck", "Head")]
    whole = [("Spine", "Neck", "Spine", "Neck"), ("Hips", "Head", "Hips", "Head")]
    for pairs, mean_tolerance, max_tolerance in ((exact, 1e-6, 1e-6), (merged, 4.0, 10.0), (whole, 1.0, 4.0)):
        for a, b, ja, jb in pairs:
            error = _vector_angle_deg(h_pos[:, h(b)] - h_pos[:, h(a)], s_pos[:, j(jb)] - s_pos[:, j(ja)])
            assert error.mean() < mean_tolerance and error.max() < max_tolerance, (
                f"{a}->{b}: mean {error.mean():.3g}, max {error.max():.3g} deg"
            )
    head_tip = 0.01 * skeleton.offsets[j("HeadEnd")]  # the head bone's direction, rest T-pose offset
    error = _vector_angle_deg(quat_apply(h_rot[:, h("Head")], head_tip), s_pos[:, j("HeadEnd")] - s_pos[:, j("Head")])
    assert error.max() < 1e-6


def test_optional_finger_bones_are_skipped_for_a_fingerless_skeleton(named, named_retargeter: Retargeter) -> None:
    clip = drop_joints_matching(named, FINGER_PATTERNS + END_PATTERNS)
    body = Retargeter(clip.skeleton, load_skeleton_map("zeggs"))
    assert body.num_bones == 22 and not any("Index" in b for b in body.bone_names)
    full, _ = named_retargeter.retarget(named.rotations[:50], named.positions[:50, 0])
    mine, _ = body.retarget(clip.rotations[:50], clip.positions[:50, 0])
    keep = [named_retargeter.bone_names.index(b) for b in body.bone_names]
    assert _angle_deg(mine, full[:, keep]).max() < 1e-6
    np.testing.assert_allclose(body.rest_positions, named_retargeter.rest_positions[keep], atol=1e-12)


def test_derived_tpose_of_an_apose_skeleton() -> None:
    base, apose = _apose_local()
    skeleton = _pose_skeleton(base, apose)
    text = _shipped_text("humanoid").replace('mode = "rest"', 'mode = "directions"')
    r = Retargeter(skeleton, parse_skeleton_map(text, "apose.toml"))
    _, tpose_pos = forward_kinematics(r.tpose_rotations, skeleton.offsets, skeleton.parents)
    for a, b, direction in (
        ("LeftUpperArm", "LeftLowerArm", X),
        ("LeftLowerArm", "LeftHand", X),
        ("RightUpperArm", "RightLowerArm", -X),
        ("Spine", "Chest", Y),
        ("Chest", "UpperChest", Y),
        ("LeftUpperLeg", "LeftLowerLeg", -Y),
    ):
        assert _vector_angle_deg(tpose_pos[skeleton.index(b)] - tpose_pos[skeleton.index(a)], direction) < 1e-6
    _identity_except(r, r.retarget(r.tpose_rotations, skeleton.offsets[0])[0], {})
    # Any pose: D(b) = W(j) W_t(j)^-1 and local = D(parent)^-1 D(b), straight from forward kinematics.
    pose = _random_unit_quats(np.random.default_rng(5), (6, skeleton.num_joints))
    got, _ = r.retarget(pose, np.zeros((6, 3)))
    world, _ = forward_kinematics(pose, np.broadcast_to(skeleton.offsets, pose.shape[:-1] + (3,)), skeleton.parents)
    tpose_world, _ = forward_kinematics(r.tpose_rotations, skeleton.offsets, skeleton.parents)
    joint = [skeleton.index(b) for b in r.bone_names]
    delta = quat_mul(world[:, joint], quat_inv(tpose_world[joint]))
    parent_delta = np.where(np.array(r.bone_parents)[:, None] < 0, quat_identity((1,)), delta[:, list(r.bone_parents)])
    assert _angle_deg(got, quat_mul(quat_inv(parent_delta), delta)).max() < 1e-6
    # Turning the upper arm 90 deg about world Z from the T-pose reads as that turn, children at rest.
    local = r.tpose_rotations.copy()
    arm = skeleton.index("LeftUpperArm")
    tpose_world, _ = forward_kinematics(local, skeleton.offsets, skeleton.parents)
    parent_world = tpose_world[skeleton.parents[arm]]
    local[arm] = quat_mul(quat_inv(parent_world), quat_mul(_rot(Z, -90.0), tpose_world[arm]))
    _identity_except(r, r.retarget(local, skeleton.offsets[0])[0], {"LeftUpperArm": _rot(Z, -90.0)})


def test_explicit_tpose_rotations() -> None:
    base = humanoid_skeleton()
    apose = quat_identity((base.num_joints,))
    for name, axis, degrees in (
        ("Head", X, 15.0),
        ("LeftUpperArm", Z, -45.0),
        ("RightUpperArm", Z, 45.0),
        ("LeftUpperLeg", Z, 10.0),
        ("RightUpperLeg", Z, -10.0),
    ):
        apose[base.index(name)] = _rot(axis, degrees)
    skeleton = _pose_skeleton(base, apose)
    # humanoid channels are "Zrotation Xrotation Yrotation": angles are Z, X, Y degrees
    explicit = (
        'mode = "explicit"\n\n[tpose.rotations]\nHead = [0.0, -15.0, 0.0]\n'
        "LeftUpperArm = [45.0, 0.0, 0.0]\nRightUpperArm = [-45.0, 0.0, 0.0]\n"
        "LeftUpperLeg = [-10.0, 0.0, 0.0]\nRightUpperLeg = [10.0, 0.0, 0.0]\n"
    )
    text = _shipped_text("humanoid").replace('mode = "rest"\n', explicit)
    r = Retargeter(skeleton, parse_skeleton_map(text, "explicit.toml"))
    assert _angle_deg(r.tpose_rotations, quat_inv(apose)).max() < 1e-9
    zero, _ = r.retarget(quat_identity((skeleton.num_joints,)), skeleton.offsets[0])
    _identity_except(
        r,
        zero,
        {
            "Head": _rot(X, 15.0),
            "LeftUpperArm": _rot(Z, -45.0),
            "RightUpperArm": _rot(Z, 45.0),
            "LeftUpperLeg": _rot(Z, 10.0),
            "RightUpperLeg": _rot(Z, -10.0),
        },
    )
    # rest offsets are the T-pose's: the humanoid's own skeleton, in metres
    order = [skeleton.index(b) for b in r.bone_names]
    np.testing.assert_allclose(r.rest_positions, 0.01 * base.offsets[order], atol=1e-12)


def test_z_up_source_axes_are_converted() -> None:
    base = humanoid_skeleton()
    to_z_up = _rot(X, 90.0)  # Y-up -> Z-up with the character then facing -Y
    skeleton = Skeleton(base.names, base.parents, quat_apply(to_z_up, base.offsets), base.channels)
    text = _shipped_text("humanoid").replace('up = "+y"', 'up = "+z"').replace('forward = "+z"', 'forward = "-y"')
    r = Retargeter(skeleton, parse_skeleton_map(text, "zup.toml"))
    y_up = Retargeter(base, load_skeleton_map("humanoid"))
    pose = _random_unit_quats(np.random.default_rng(3), (4, base.num_joints))
    root = np.array([3.0, 90.0, -5.0])
    converted = quat_mul(quat_mul(to_z_up, pose), quat_inv(to_z_up))
    got, hips = r.retarget(converted, np.broadcast_to(quat_apply(to_z_up, root), (4, 3)))
    want, want_hips = y_up.retarget(pose, np.broadcast_to(root, (4, 3)))
    assert _angle_deg(got, want).max() < 1e-6
    np.testing.assert_allclose(hips, want_hips, atol=1e-12)
    np.testing.assert_allclose(r.rest_positions, y_up.rest_positions, atol=1e-12)


def test_root_joint_above_the_hips() -> None:
    base = humanoid_skeleton()
    skeleton = Skeleton(
        ("Root",) + base.names,
        (-1,) + tuple(p + 1 for p in base.parents),
        np.vstack([np.zeros((1, 3)), base.offsets]),
        (base.channels[0],) + base.channels,
    )
    r = Retargeter(skeleton, load_skeleton_map("humanoid"))
    rng = np.random.default_rng(11)
    pose = _random_unit_quats(rng, (5, skeleton.num_joints))
    positions = np.broadcast_to(skeleton.offsets, (5, skeleton.num_joints, 3)).copy()
    positions[:, 0] = rng.normal(scale=50.0, size=(5, 3))
    rotations, hips = r.retarget(pose, positions[:, 0])
    world_rot, world_pos = forward_kinematics(pose, positions, skeleton.parents)
    np.testing.assert_allclose(hips, 0.01 * world_pos[:, 1], atol=1e-12)
    assert _angle_deg(rotations[:, 0], world_rot[:, 1]).max() < 1e-6  # Hips carries the root's turn
    assert _angle_deg(rotations[:, 1:], pose[:, [skeleton.index(b) for b in r.bone_names[1:]]]).max() < 1e-6


def test_batch_equals_frames_and_writes_into_given_arrays(humanoid_retargeter: Retargeter) -> None:
    r = humanoid_retargeter
    skeleton = r.skeleton
    rng = np.random.default_rng(7)
    pose = _random_unit_quats(rng, (3, 5, skeleton.num_joints))
    root = rng.normal(size=(3, 5, 3))
    batch, batch_hips = r.retarget(pose, root)
    out, out_hips = np.empty((r.num_bones, 4)), np.empty(3)
    for b in range(3):
        for t in range(5):
            got, got_hips = r.retarget(pose[b, t], root[b, t], out, out_hips)
            assert got is out and got_hips is out_hips
            np.testing.assert_allclose(out, batch[b, t], atol=1e-12)
            np.testing.assert_allclose(out_hips, batch_hips[b, t], atol=1e-12)
    single, _ = r.retarget(pose.astype(np.float32), root.astype(np.float32))
    assert single.dtype == np.float32
    np.testing.assert_allclose(single, batch, atol=1e-5)
    with pytest.raises(ValueError):
        r.retarget(pose[..., :-1, :], root)


def test_unknown_source_joint_names_the_map_and_joint(named, tmp_path: Path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text(_shipped_text("zeggs").replace('"LeftForeArm"', '"LeftForearm"'), encoding="utf-8")
    with pytest.raises(GesturecastError, match=r"mine\.toml.*LeftForearm"):
        Retargeter(named.skeleton, load_skeleton_map(path))


@pytest.mark.parametrize(
    "change, message",
    [
        (('LeftHand = "LeftHand"', 'LeftPalm = "LeftHand"'), "LeftPalm.*not a Unity HumanBodyBones"),
        (('units = "cm"', 'units = "furlong"'), "units"),
        (('up = "+y"', 'up = "+z"\nupp = 1'), "unknown key.*upp"),
        (('forward = "+z"', 'forward = "-y"'), "different axes"),
        (('Head = "Head"', 'Head = "Neck"'), "more than one bone"),
        (('Hips = "Hips"', ""), "must map Hips"),
        (('mode = "rest"', 'mode = "explicit"'), "tpose.rotations"),
        (("[bones]", "[bones"), "invalid TOML"),
    ],
)
def test_bad_maps_are_reported_with_the_file(change: tuple[str, str], message: str) -> None:
    text = _shipped_text("zeggs")
    assert change[0] in text
    with pytest.raises(InputFileError, match=r"bad\.toml.*" + message):
        parse_skeleton_map(text.replace(change[0], change[1], 1), "bad.toml")


def test_chain_not_down_the_hierarchy_is_reported(named) -> None:
    text = _shipped_text("zeggs").replace('["Spine", "Spine1"]', '["Spine1", "Spine"]')
    with pytest.raises(InputFileError, match="Spine.*Spine1.*not above"):
        Retargeter(named.skeleton, parse_skeleton_map(text, "order.toml"))
    text = (
        _shipped_text("zeggs")
        .replace('LeftHand = "LeftHand"', 'LeftHand = "RightHand"')
        .replace('RightHand = "RightHand"', 'RightHand = "LeftHand"')
    )
    with pytest.raises(InputFileError, match="not below"):
        Retargeter(named.skeleton, parse_skeleton_map(text, "swap.toml"))


def test_unknown_map_name_lists_the_shipped_ones() -> None:
    with pytest.raises(GesturecastError, match="zeggs"):
        load_skeleton_map("no_such_rig")
