"""Retarget a motion clip from one skeleton onto another through normalized humanoid bones.

Both skeletons are read through a skeleton map (configs/skeletons/*.toml; chosen automatically: the shipped map
that covers a skeleton with the most of its joints). The source's bone rotations relative to its own T-pose,
D(b) = A W(j_b) W_t(j_b)^-1 A^-1 (retarget.py), are put on the target bone by bone: the target's last joint of
bone b gets the world rotation A'^-1 D(b) A' W'_t(j'_b), every other target joint keeps its T-pose local rotation,
and a target bone the source lacks turns with its nearest mapped ancestor. The Hips position is scaled by the ratio
of the two skeletons' hip heights above the floor in their T-poses, so units, proportions and axes all convert.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.core.humanoid_bones import TREE_PARENT
from gesturecast.model.geometry.retarget import Retargeter
from gesturecast.model.geometry.rotations import quat_apply, quat_identity, quat_inv, quat_mul, quat_to_matrix
from gesturecast.model.geometry.skeleton import Motion, Skeleton, forward_kinematics
from gesturecast.model.geometry.skeleton_maps import SkeletonMap, load_skeleton_map, shipped_skeleton_maps


def strip_namespaces(skeleton: Skeleton) -> Skeleton:
    """The skeleton with each joint's namespace ("mixamorig:Hips" -> "Hips") removed, so one map reads every
    export of a rig; unchanged when no joint has one or stripping would make two names equal."""
    names = tuple(name.rpartition(":")[2] for name in skeleton.names)
    if names == skeleton.names or len(set(names)) != len(names) or not all(names):
        return skeleton
    return Skeleton(
        names,
        skeleton.parents,
        skeleton.offsets,
        skeleton.channels,
        skeleton.end_sites,
        skeleton.units,
        skeleton.up_axis,
    )


def map_joints(skeleton_map: SkeletonMap) -> tuple[str, ...]:
    """The source joints a map needs (its [bones] chains; optional bones are not needed)."""
    return tuple(joint for _, chain in skeleton_map.bones for joint in chain)


def _used_joints(skeleton_map: SkeletonMap, names: set[str]) -> int:
    """How many of a skeleton's joints (`names`) the map reads, optional bones included."""
    return sum(joint in names for _, chain in skeleton_map.bones + skeleton_map.optional_bones for joint in chain)


def covering_retargeter(skeleton: Skeleton, maps: Sequence[str] | None = None) -> Retargeter | None:
    """A retargeter for `skeleton` by the map (of `maps`, default the shipped ones) that has all the joints it needs
    and reads the most of the skeleton's joints (namespaces stripped), or None when no map covers it."""
    stripped = strip_namespaces(skeleton)
    candidates = []
    for name in sorted(maps if maps is not None else shipped_skeleton_maps()):
        skeleton_map = load_skeleton_map(name)
        for named in dict.fromkeys((skeleton, stripped)):
            names = set(named.names)
            if all(joint in names for joint in map_joints(skeleton_map)):
                candidates.append((-_used_joints(skeleton_map, names), name, named, skeleton_map))
                break
    for _, _, named, skeleton_map in sorted(candidates, key=lambda c: c[:2]):
        try:
            return Retargeter(named, skeleton_map)
        except GesturecastError:
            continue
    return None


def nearest_map_gap(skeleton: Skeleton) -> tuple[str, tuple[str, ...]]:
    """The shipped map that lacks the fewest of `skeleton`'s joints, and those joints (for error messages)."""
    names = set(strip_namespaces(skeleton).names)
    gaps = []
    for name in shipped_skeleton_maps():
        needed = map_joints(load_skeleton_map(name))
        gaps.append((sum(j not in names for j in needed), name, tuple(j for j in needed if j not in names)))
    _, name, missing = min(gaps)
    return name, missing


def hip_height(retargeter: Retargeter) -> float:
    """Height of the Hips above the floor in the T-pose, in metres: the floor is the origin when the skeleton stands
    on or above it (ZEGGS, the humanoid), else its lowest joint or end site (a rig whose root offset is zero)."""
    skeleton = retargeter.skeleton
    world_rot, world_pos = forward_kinematics(retargeter.tpose_rotations, skeleton.offsets, skeleton.parents)
    ends = [world_pos[j] + quat_apply(world_rot[j], np.array(offset)) for j, offset in skeleton.end_sites]
    up = retargeter.skeleton_map.scale * quat_to_matrix(retargeter.axes)[1]
    heights = np.vstack([world_pos, *ends]) @ up
    return float(heights[retargeter.chains[0][0]] - min(0.0, heights.min()))


class ClipRetargeter:
    """Puts motions of the `source` retargeter's skeleton onto the `target` retargeter's skeleton (see the module
    docstring); both retargeters' maps say how their skeleton's bones relate to the humanoid's."""

    def __init__(self, source: Retargeter, target: Retargeter) -> None:
        self.source, self.target = source, target
        source_bones = {bone: h for h, bone in enumerate(source.bone_names)}
        self._from_source = []
        for bone in target.bone_names:
            while bone not in source_bones:
                bone = TREE_PARENT[bone]
            self._from_source.append(source_bones[bone])
        skeleton = target.skeleton
        tpose_world, _ = forward_kinematics(target.tpose_rotations, skeleton.offsets, skeleton.parents)
        self._last_joint = {chain[-1]: h for h, chain in enumerate(target.chains)}
        # world(j) = A'^-1 D(b) A' W'_t(j): the factors on either side of D(b), per target bone
        self._before = quat_inv(target.axes)
        self._after = {j: quat_mul(target.axes, tpose_world[j]) for j in self._last_joint}
        source_height, target_height = hip_height(source), hip_height(target)
        if not (source_height > 0 and target_height > 0):
            raise GesturecastError("retargeting needs skeletons whose Hips stand above their feet in the T-pose")
        self._hips_scale = target_height / source_height
        self._to_target = quat_to_matrix(target.axes) / target.skeleton_map.scale  # humanoid metres -> target (rows)

    def _source_world(self, motion: Motion) -> tuple[np.ndarray, np.ndarray]:
        """The source's normalized humanoid world rotations D (T, H_s, 4) and Hips position (T, 3) in metres."""
        local, hips = self.source.retarget(motion.rotations, motion.positions[:, 0])
        world = np.empty_like(local)
        for h, parent in enumerate(self.source.bone_parents):
            world[:, h] = local[:, h] if parent < 0 else quat_mul(world[:, parent], local[:, h])
        return world, hips

    def __call__(self, motion: Motion) -> Motion:
        """The motion (on the source's skeleton, any fps) on the target's skeleton, at the same fps."""
        source_world, hips = self._source_world(motion)
        skeleton = self.target.skeleton
        frames = motion.num_frames
        world = np.empty((frames, skeleton.num_joints, 4))
        local = np.empty_like(world)
        for j, parent in enumerate(skeleton.parents):
            parent_world = world[:, parent] if parent >= 0 else quat_identity((frames,))
            if j in self._last_joint:
                bone = source_world[:, self._from_source[self._last_joint[j]]]
                world[:, j] = quat_mul(quat_mul(self._before, bone), self._after[j])
                local[:, j] = quat_mul(quat_inv(parent_world), world[:, j])
            else:
                local[:, j] = self.target.tpose_rotations[j]
                world[:, j] = quat_mul(parent_world, local[:, j])
        positions = np.broadcast_to(skeleton.offsets, (frames, skeleton.num_joints, 3)).copy()
        position = (self._hips_scale * hips) @ self._to_target
        joint = self.target.chains[0][0]
        while skeleton.parents[joint] >= 0:
            position = position - quat_apply(world[:, skeleton.parents[joint]], skeleton.offsets[joint])
            joint = skeleton.parents[joint]
        positions[:, joint] = position
        return Motion(skeleton, local, positions, motion.fps)


def _listed(names: Sequence[str], shown: int = 6) -> str:
    """The first `shown` names, comma-separated, and how many more there are."""
    more = f" (+{len(names) - shown} more)" if len(names) > shown else ""
    return ", ".join(names[:shown]) + more


def retarget_clip(motion: Motion, target: Skeleton, path: str | Path) -> Motion:
    """A style clip `motion` on the model's skeleton `target` by the shipped maps that cover both; a clip no map
    covers is a one-line InputFileError naming `path`, the model's joints it lacks and those the nearest map lacks."""
    target_retargeter = covering_retargeter(target)
    if target_retargeter is None:
        raise InputFileError(path, "style clip is not on the model's skeleton, and no shipped skeleton map covers that")
    source_retargeter = covering_retargeter(motion.skeleton)
    if source_retargeter is None:
        lacking = [name for name in target.names if name not in motion.skeleton.names]
        nearest, missing = nearest_map_gap(motion.skeleton)
        raise InputFileError(
            path,
            f"style clip skeleton lacks joints the model needs: {_listed(lacking)}, and no skeleton map covers it "
            f"(shipped: {', '.join(shipped_skeleton_maps())}; the nearest, {nearest}, lacks {_listed(missing)})",
        )
    try:
        moved = ClipRetargeter(source_retargeter, target_retargeter)(motion)
    except GesturecastError as exc:
        raise InputFileError(path, f"style clip cannot be retargeted: {exc}") from None
    return Motion(target, moved.rotations, moved.positions, moved.fps)
