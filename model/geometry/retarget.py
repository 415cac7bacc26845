"""Retarget source joint rotations to normalized Unity humanoid bones (the VMC / VRM 0.x convention).

A skeleton map (configs/skeletons/*.toml) names, for each HumanBodyBones bone, the source joint or the
chain of source joints merged into it, the source's units and axes, and how to find its T-pose. With
W(j) a joint's world rotation and W_t(j) the same in the T-pose, a bone's normalized world rotation is
D(b) = W(j) W_t(j)^-1 (j: the last joint of its chain) and its local rotation D(parent(b))^-1 D(b), so
the T-pose reads as identity on every bone. Results are right-handed, Y-up, +Z forward, in metres.
The map format and its reading are in skeleton_maps.py.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from gesturecast.model.core.errors import InputFileError
from gesturecast.model.core.humanoid_bones import HUMANOID_TREE, SIDES, TREE_PARENT
from gesturecast.model.geometry.rotations import (
    euler_to_quat,
    quat_apply,
    quat_between,
    quat_from_matrix,
    quat_identity,
    quat_inv,
    quat_mul,
    quat_to_matrix,
)
from gesturecast.model.geometry.skeleton import Skeleton, forward_kinematics
from gesturecast.model.geometry.skeleton_maps import AXES, SkeletonMap

_MIN_LENGTH = 1e-9

# The bone whose start is this bone's tip, for T-poses derived from bone directions.
_NEXT: Mapping[str, str] = {
    "Spine": "Chest",
    "Chest": "UpperChest",
    "UpperChest": "Neck",
    "Neck": "Head",
    **{
        side + a: side + b
        for side in SIDES
        for a, b in (
            ("UpperArm", "LowerArm"),
            ("LowerArm", "Hand"),
            ("Hand", "MiddleProximal"),
            ("UpperLeg", "LowerLeg"),
            ("LowerLeg", "Foot"),
        )
    },
}
# T-pose bone directions in the humanoid frame (X = the character's left, Y up, Z forward).
_TPOSE_DIRECTIONS: Mapping[str, tuple[float, float, float]] = {
    **{bone: (0.0, 1.0, 0.0) for bone in ("Spine", "Chest", "UpperChest", "Neck", "Head")},
    **{
        side + part: (1.0 if side == "Left" else -1.0, 0.0, 0.0)
        for side in SIDES
        for part in ("UpperArm", "LowerArm", "Hand")
    },
    **{side + part: (0.0, -1.0, 0.0) for side in SIDES for part in ("UpperLeg", "LowerLeg")},
}


def _axes_rotation(up: str, forward: str) -> np.ndarray:
    """Quaternion taking source coordinates to the humanoid's (Y-up, +Z forward, +X the character's left)."""
    up_v, forward_v = np.array(AXES[up]), np.array(AXES[forward])
    return quat_from_matrix(np.stack([np.cross(up_v, forward_v), up_v, forward_v]))


def _is_ancestor(skeleton: Skeleton, ancestor: int, joint: int) -> bool:
    """Whether `ancestor` lies strictly above `joint` in the source hierarchy."""
    parent = skeleton.parents[joint]
    while parent >= 0 and parent != ancestor:
        parent = skeleton.parents[parent]
    return parent == ancestor and ancestor >= 0


def _resolve_chains(skeleton: Skeleton, skeleton_map: SkeletonMap) -> dict[str, tuple[int, ...]]:
    """Joint indices of each usable bone, in HUMANOID_TREE order; errors name the map file and the joint."""
    names = set(skeleton.names)
    chains = dict(skeleton_map.bones)
    for bone, chain in skeleton_map.bones:
        for joint in chain:
            if joint not in names:
                similar = [n for n in skeleton.names if joint.lower() in n.lower() or n.lower() in joint.lower()]
                hint = f"; similar: {', '.join(similar[:5])}" if similar else ""
                raise InputFileError(
                    skeleton_map.where, f"bone {bone}: source joint {joint!r} is not in the skeleton{hint}"
                )
    chains.update((bone, chain) for bone, chain in skeleton_map.optional_bones if all(j in names for j in chain))
    resolved = {bone: tuple(skeleton.index(j) for j in chains[bone]) for bone, _ in HUMANOID_TREE if bone in chains}
    for bone, chain in resolved.items():
        for upper, lower in zip(chain, chain[1:]):
            if not _is_ancestor(skeleton, upper, lower):
                raise InputFileError(
                    skeleton_map.where,
                    f"bone {bone}: joint {skeleton.names[upper]!r} is not above "
                    f"{skeleton.names[lower]!r}; list a chain from the root side down",
                )
    return resolved


def _mapped_parent(bone: str, mapped: Mapping[str, Any]) -> str | None:
    """Nearest ancestor of `bone` in Unity's hierarchy that the map provides (None for Hips)."""
    parent = TREE_PARENT[bone]
    while parent is not None and parent not in mapped:
        parent = TREE_PARENT[parent]
    return parent


def _joint_path(skeleton: Skeleton, above: int, joint: int) -> tuple[int, ...]:
    """Source joints strictly below `above` (-1: from the root) down to `joint`, root side first."""
    path = [joint]
    while skeleton.parents[path[-1]] != above:
        if skeleton.parents[path[-1]] < 0:
            raise ValueError(f"joint {skeleton.names[above]} is not above {skeleton.names[joint]}")
        path.append(skeleton.parents[path[-1]])
    return tuple(reversed(path))


def _channel_order(skeleton: Skeleton, joint: int, where: str) -> str:
    """Euler order of a joint's BVH rotation channels (for explicit T-pose angles)."""
    order = "".join(c[0] for c in skeleton.channels[joint] if c.endswith("rotation"))
    if len(order) != 3:
        raise InputFileError(
            where,
            f"[tpose.rotations] {skeleton.names[joint]}: the joint has no three rotation channels; give [tpose] order",
        )
    return order


def _explicit_tpose(skeleton: Skeleton, skeleton_map: SkeletonMap) -> np.ndarray:
    """Local T-pose rotations (J, 4) from the map's per-joint Euler degrees (identity elsewhere)."""
    local = quat_identity((skeleton.num_joints,))
    for joint, angles in skeleton_map.tpose_rotations:
        if joint not in skeleton.names:
            raise InputFileError(
                skeleton_map.where, f"[tpose.rotations]: source joint {joint!r} is not in the skeleton"
            )
        j = skeleton.index(joint)
        order = skeleton_map.tpose_order or _channel_order(skeleton, j, skeleton_map.where)
        local[j] = euler_to_quat(np.radians(np.array(angles)), order)
    return local


def _bone_tip(
    skeleton: Skeleton, chains: Mapping[str, tuple[int, ...]], bone: str, world_rot: np.ndarray, world_pos: np.ndarray
) -> np.ndarray | None:
    """Where a bone ends: the start of the next mapped bone along the limb, else its longest child offset."""
    following = _NEXT.get(bone)
    while following is not None and following not in chains:
        following = _NEXT.get(following)
    if following is not None:
        return world_pos[chains[following][0]]
    last = chains[bone][-1]
    ends = [skeleton.offsets[c] for c in skeleton.children(last)]
    ends += [np.array(offset) for j, offset in skeleton.end_sites if j == last]
    if not ends:
        return None
    longest = max(ends, key=lambda o: float(np.linalg.norm(o)))
    return world_pos[last] + quat_apply(world_rot[last], longest)


def _directions_tpose(skeleton: Skeleton, chains: Mapping[str, tuple[int, ...]], axes: np.ndarray) -> np.ndarray:
    """Local T-pose rotations (J, 4) turning each spine, arm and leg bone to its T-pose direction.

    Bones are visited parents first; each turn is the minimal rotation of the bone's first joint taking
    head -> tip to the target direction, so the bone's roll stays that of the rest pose.
    """
    local = quat_identity((skeleton.num_joints,))
    to_source = quat_inv(axes)
    for bone, chain in chains.items():
        if bone not in _TPOSE_DIRECTIONS:
            continue
        world_rot, world_pos = forward_kinematics(local, skeleton.offsets, skeleton.parents)
        tip = _bone_tip(skeleton, chains, bone, world_rot, world_pos)
        head = chain[0]
        if tip is None or np.linalg.norm(tip - world_pos[head]) < _MIN_LENGTH:
            continue
        turn = quat_between(tip - world_pos[head], quat_apply(to_source, np.array(_TPOSE_DIRECTIONS[bone])))
        parent = skeleton.parents[head]
        parent_rot = world_rot[parent] if parent >= 0 else quat_identity(())
        local[head] = quat_mul(quat_mul(quat_inv(parent_rot), turn), world_rot[head])
    return local


def tpose_local_rotations(
    skeleton: Skeleton, skeleton_map: SkeletonMap, chains: Mapping[str, tuple[int, ...]] | None = None
) -> np.ndarray:
    """The source's T-pose as local rotations (J, 4), by the map's T-pose mode."""
    if skeleton_map.tpose == "explicit":
        return _explicit_tpose(skeleton, skeleton_map)
    if skeleton_map.tpose == "directions":
        chains = _resolve_chains(skeleton, skeleton_map) if chains is None else chains
        return _directions_tpose(skeleton, chains, _axes_rotation(skeleton_map.up, skeleton_map.forward))
    return quat_identity((skeleton.num_joints,))


_BASIS = np.eye(4)
# (x y)_i = sum_jk _PRODUCT[i, 4j + k] x_j y_k: the Hamilton product as one matrix on the outer product.
_PRODUCT_T = np.ascontiguousarray(quat_mul(np.repeat(_BASIS, 4, axis=0), np.tile(_BASIS, (4, 1))))


def _left_matrix(q: np.ndarray) -> np.ndarray:
    """4x4 M with M @ x == q x (quaternion product)."""
    return quat_mul(q, _BASIS).T


def _right_matrix(q: np.ndarray) -> np.ndarray:
    """4x4 M with M @ x == x q (quaternion product)."""
    return quat_mul(_BASIS, q).T


def _bone_terms(
    skeleton: Skeleton,
    where: str,
    chains: Mapping[str, tuple[int, ...]],
    parents: list[str | None],
    tpose: np.ndarray,
    axes: np.ndarray,
) -> tuple[list[tuple[int, ...]], np.ndarray, np.ndarray]:
    """Per bone: source joints from below its parent bone's last joint to its own, the constant 4x4 matrix
    K = left(A W_t(parent's last)) right(W_t(own last)^-1 A^-1), and its T-pose offset from the parent bone.
    """
    tpose_world, tpose_pos = forward_kinematics(tpose, skeleton.offsets, skeleton.parents)
    paths, constants, rest = [], [], []
    for (bone, chain), parent in zip(chains.items(), parents):
        first, last = chain[0], chain[-1]
        above = -1 if parent is None else chains[parent][-1]
        if above >= 0 and not _is_ancestor(skeleton, above, first):
            raise InputFileError(
                where,
                f"bone {bone}: joint {skeleton.names[first]!r} is not below "
                f"the joint {skeleton.names[above]!r} of its parent bone {parent}",
            )
        paths.append(_joint_path(skeleton, above, last))
        before = quat_mul(axes, tpose_world[above]) if above >= 0 else axes
        after = quat_mul(quat_inv(tpose_world[last]), quat_inv(axes))
        constants.append(_left_matrix(before) @ _right_matrix(after))
        rest.append(tpose_pos[first] - (tpose_pos[chains[parent][0]] if parent is not None else 0.0))
    return paths, np.asarray(constants), np.asarray(rest)


@dataclass
class _Scratch:
    """Preallocated work arrays for one leading shape and dtype of input."""

    padded: np.ndarray  # (..., J + 1, 4): the input with an identity row at J (pads short joint paths)
    product: np.ndarray  # (..., H, 4)
    factor: np.ndarray  # (..., H, 4)
    outer: np.ndarray  # (..., H, 4, 4)


class Retargeter:
    """Maps a source skeleton's local rotations and root position to normalized humanoid bone rotations.

    Per bone b with parent bone p, local(b) = A W_t(j_p) [L(k_1) ... L(k_n)] W_t(j_b)^-1 A^-1, where
    k_1..k_n are the source joints from below j_p down to j_b and A turns source axes into the
    humanoid's: a gather, a few small products and one constant 4x4 matrix per bone.
    Attributes: `bone_names` (H, in HUMANOID_TREE order) and `bone_parents` (-1 for Hips), the humanoid
    `rest_positions` (H, 3) in metres (Hips: its height above the origin), the source's T-pose as local
    rotations `tpose_rotations` (J, 4), each bone's source joints `chains` (root side first) and the rotation
    `axes` taking source axes to the humanoid's.
    """

    def __init__(self, skeleton: Skeleton, skeleton_map: SkeletonMap) -> None:
        chains = _resolve_chains(skeleton, skeleton_map)
        self.skeleton = skeleton
        self.skeleton_map = skeleton_map
        self.bone_names: tuple[str, ...] = tuple(chains)
        parent_names = [_mapped_parent(bone, chains) for bone in self.bone_names]
        self.bone_parents: tuple[int, ...] = tuple(-1 if p is None else self.bone_names.index(p) for p in parent_names)
        axes = _axes_rotation(skeleton_map.up, skeleton_map.forward)
        self.chains: tuple[tuple[int, ...], ...] = tuple(chains.values())
        self.axes = axes
        self.axes.setflags(write=False)
        self.tpose_rotations = tpose_local_rotations(skeleton, skeleton_map, chains)
        self.tpose_rotations.setflags(write=False)
        self._axes_scaled = skeleton_map.scale * quat_to_matrix(axes)
        paths, constants, rest = _bone_terms(
            skeleton, skeleton_map.where, chains, parent_names, self.tpose_rotations, axes
        )
        self.rest_positions = rest @ self._axes_scaled.T
        self.rest_positions.setflags(write=False)
        self._path_length = max(len(p) for p in paths)
        identity_slot = skeleton.num_joints
        self._path_index = np.array([p + (identity_slot,) * (self._path_length - len(p)) for p in paths], dtype=np.intp)
        self._constants = constants
        self._hips_path = _joint_path(skeleton, -1, chains["Hips"][0])
        self._scratch: _Scratch | None = None

    @property
    def num_bones(self) -> int:
        """Number of humanoid bones H this map provides for this skeleton."""
        return len(self.bone_names)

    def _scratch_for(self, lead: tuple[int, ...], dtype: np.dtype) -> _Scratch:
        """Work arrays for this leading shape and dtype; the single-frame ones are kept for the next call."""
        s = self._scratch
        if s is not None and s.product.shape[:-2] == lead and s.product.dtype == dtype:
            return s
        bones, joints = self.num_bones, self.skeleton.num_joints
        padded = np.zeros(lead + (joints + 1, 4), dtype=dtype)
        padded[..., joints, 0] = 1.0
        s = _Scratch(
            padded,
            np.empty(lead + (bones, 4), dtype),
            np.empty(lead + (bones, 4), dtype),
            np.empty(lead + (bones, 4, 4), dtype),
        )
        if not lead:
            self._scratch = s
        return s

    def retarget(
        self,
        local_rotations: np.ndarray,
        root_position: np.ndarray,
        out_rotations: np.ndarray | None = None,
        out_hips: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Humanoid local rotations (..., H, 4) wxyz and the Hips position (..., 3) in metres.

        Input: the source's local rotations (..., J, 4) and its root joint's position (..., 3) in source
        units; leading dims (frames, batch) are kept. Pass `out_*` to write into preallocated arrays.
        """
        rotations = np.asarray(local_rotations)
        root = np.asarray(root_position)
        joints = self.skeleton.num_joints
        if rotations.shape[-2:] != (joints, 4):
            raise ValueError(f"local rotations must be (..., {joints}, 4), got {rotations.shape}")
        lead = rotations.shape[:-2]
        if root.shape != lead + (3,):
            raise ValueError(f"root position must be {lead + (3,)}, got {root.shape}")
        dtype = np.result_type(rotations.dtype, np.float32)
        if out_rotations is None:
            out_rotations = np.empty(lead + (self.num_bones, 4), dtype)
        if out_hips is None:
            out_hips = np.empty(lead + (3,), dtype)
        s = self._scratch_for(lead, dtype)
        if self._path_length == 1:
            np.take(rotations, self._path_index[:, 0], axis=-2, out=s.product)
        else:
            s.padded[..., :joints, :] = rotations
            np.take(s.padded, self._path_index[:, 0], axis=-2, out=s.product)
            outer_flat = s.outer.reshape(lead + (self.num_bones, 16))
            for step in range(1, self._path_length):
                np.take(s.padded, self._path_index[:, step], axis=-2, out=s.factor)
                np.multiply(s.product[..., :, None], s.factor[..., None, :], out=s.outer)
                np.matmul(outer_flat, _PRODUCT_T, out=s.product)
        np.matmul(self._constants, s.product[..., None], out=out_rotations[..., None])
        self._hips_position(rotations, root, out_hips)
        return out_rotations, out_hips

    def _hips_position(self, rotations: np.ndarray, root: np.ndarray, out: np.ndarray) -> None:
        """World position of the Hips bone's first joint in humanoid axes and metres, into `out`.

        Joints between the root and the Hips joint (rare) sit at their rest offsets.
        """
        position = root
        if len(self._hips_path) > 1:
            rotation = rotations[..., self._hips_path[0], :]
            for joint in self._hips_path[1:]:
                position = position + quat_apply(rotation, self.skeleton.offsets[joint])
                rotation = quat_mul(rotation, rotations[..., joint, :])
        np.matmul(position, self._axes_scaled.T, out=out)
