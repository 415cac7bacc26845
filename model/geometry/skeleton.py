"""Skeletons and motions: joint hierarchy, forward kinematics, joint selection and resampling.

A `Motion` stores local joint transforms (quaternion wxyz + translation) per frame; forward kinematics
turns them into world transforms. Everything here is exact: dropping joints folds their transforms
into the kept descendants so that the kept joints' world transforms do not change.
"""

from __future__ import annotations

import fnmatch
import re
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Any

import numpy as np

from gesturecast.model.core.arrays import namespace
from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.geometry.rotations import (
    quat_apply,
    quat_identity,
    quat_mul,
    quat_normalize,
    quat_slerp,
    quat_unroll,
)

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
FINGER_PATTERNS = ("*HandThumb*", "*HandIndex*", "*HandMiddle*", "*HandRing*", "*HandPinky*", "*Finger*")
END_PATTERNS = ("*End",)
_RIGID_TOLERANCE = 1e-6


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A joint hierarchy in topological order (parents[j] < j) with rest offsets and BVH channel layout."""

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_sites: tuple[tuple[int, tuple[float, float, float]], ...] = ()
    units: str = "cm"
    up_axis: str = "y"

    def __post_init__(self) -> None:
        object.__setattr__(self, "names", tuple(str(n) for n in self.names))
        object.__setattr__(self, "parents", tuple(int(p) for p in self.parents))
        object.__setattr__(self, "channels", tuple(tuple(str(c) for c in cs) for cs in self.channels))
        object.__setattr__(
            self, "end_sites", tuple((int(j), tuple(float(v) for v in off)) for j, off in self.end_sites)
        )
        offsets = np.array(self.offsets, dtype=np.float64).reshape(-1, 3)
        offsets.setflags(write=False)
        object.__setattr__(self, "offsets", offsets)
        count = len(self.names)
        if not (len(self.parents) == len(self.channels) == offsets.shape[0] == count):
            raise GesturecastError(
                f"skeleton: {count} names, {len(self.parents)} parents, {offsets.shape[0]} offsets and "
                f"{len(self.channels)} channel lists must have the same length"
            )
        if len(set(self.names)) != count:
            raise GesturecastError("skeleton: joint names must be unique")
        for j, p in enumerate(self.parents):
            if not -1 <= p < j:
                raise GesturecastError(f"skeleton: joint {self.names[j]!r} has parent {p}; need -1 <= parent < {j}")
        for j, _ in self.end_sites:
            if not 0 <= j < count:
                raise GesturecastError(f"skeleton: end site attached to joint {j}, which does not exist")

    @property
    def num_joints(self) -> int:
        """Number of joints (end sites excluded)."""
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of joint `name`; a clear error names the nearest spellings when it is unknown."""
        try:
            return self.names.index(name)
        except ValueError:
            similar = [n for n in self.names if name.lower() in n.lower() or n.lower() in name.lower()]
            hint = f"; similar: {', '.join(similar[:5])}" if similar else ""
            raise GesturecastError(f"skeleton has no joint {name!r}{hint}") from None

    def children(self, j: int) -> tuple[int, ...]:
        """Direct children of joint j (j = -1 gives the roots)."""
        return tuple(k for k, p in enumerate(self.parents) if p == j)

    def has_positions(self, j: int) -> bool:
        """Whether joint j carries position channels (its local translation is animated)."""
        return any(c in POSITION_CHANNELS for c in self.channels[j])

    @cached_property
    def position_mask(self) -> np.ndarray:
        """(J, 1) float: 1 for joints with position channels, 0 for the others (read-only, computed once:
        every decoded frame uses it)."""
        mask = np.array([[1.0] if self.has_positions(j) else [0.0] for j in range(self.num_joints)])
        mask.setflags(write=False)
        return mask

    def to_dict(self) -> dict[str, Any]:
        """Plain lists, strings and floats only, so it can live inside a weights_only torch checkpoint."""
        return {
            "names": list(self.names),
            "parents": list(self.parents),
            "offsets": self.offsets.tolist(),
            "channels": [list(cs) for cs in self.channels],
            "end_sites": [[j, list(off)] for j, off in self.end_sites],
            "units": self.units,
            "up_axis": self.up_axis,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Skeleton:
        """Inverse of `to_dict`."""
        try:
            return cls(
                names=tuple(data["names"]),
                parents=tuple(data["parents"]),
                offsets=np.asarray(data["offsets"], dtype=np.float64),
                channels=tuple(tuple(cs) for cs in data["channels"]),
                end_sites=tuple((j, tuple(off)) for j, off in data.get("end_sites", [])),
                units=str(data.get("units", "cm")),
                up_axis=str(data.get("up_axis", "y")),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise GesturecastError(f"invalid skeleton description: {exc}") from None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Skeleton):
            return NotImplemented
        return (
            self.names == other.names
            and self.parents == other.parents
            and self.channels == other.channels
            and self.end_sites == other.end_sites
            and self.units == other.units
            and self.up_axis == other.up_axis
            and np.array_equal(self.offsets, other.offsets)
        )

    __hash__ = object.__hash__


@dataclass(eq=False)
class Motion:
    """Local joint transforms over time: rotations (T, J, 4) wxyz and translations (T, J, 3) at `fps`."""

    skeleton: Skeleton
    rotations: np.ndarray
    positions: np.ndarray
    fps: float

    def __post_init__(self) -> None:
        self.rotations = np.asarray(self.rotations, dtype=np.float64)
        self.positions = np.asarray(self.positions, dtype=np.float64)
        count = self.skeleton.num_joints
        if self.rotations.ndim != 3 or self.rotations.shape[1:] != (count, 4):
            raise GesturecastError(f"motion rotations must be (T, {count}, 4), got {self.rotations.shape}")
        if self.positions.shape != self.rotations.shape[:2] + (3,):
            raise GesturecastError(
                f"motion positions must be {self.rotations.shape[:2] + (3,)}, got {self.positions.shape}"
            )
        if not self.fps > 0:
            raise GesturecastError(f"motion fps must be positive, got {self.fps}")
        self.fps = float(self.fps)

    @property
    def num_frames(self) -> int:
        """Number of frames T."""
        return int(self.rotations.shape[0])

    @property
    def duration(self) -> float:
        """Length in seconds (frames / fps, as a take's audio is long)."""
        return self.num_frames / self.fps

    def world(self) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (T, J, 4) and world positions (T, J, 3) by forward kinematics."""
        return forward_kinematics(self.rotations, self.positions, self.skeleton.parents)


@lru_cache(maxsize=64)
def _fk_levels(parents: tuple[int, ...]) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """Joints grouped by depth: per level the joint indices and their parents' places in the previous level."""
    depth = [0] * len(parents)
    for j, p in enumerate(parents):
        depth[j] = 0 if p < 0 else depth[p] + 1
    levels: list[tuple[np.ndarray, np.ndarray]] = []
    place: dict[int, int] = {}
    for d in range(max(depth, default=-1) + 1):
        joints = [j for j in range(len(parents)) if depth[j] == d]
        where = [place[parents[j]] if d else -1 for j in joints]
        place = {j: i for i, j in enumerate(joints)}
        levels.append((np.array(joints, dtype=np.int64), np.array(where, dtype=np.int64)))
    return tuple(levels)


def _take(x: Any, index: np.ndarray) -> Any:
    """x[..., index, :] (joints axis) for numpy arrays and torch tensors alike."""
    return x[..., index, :]


def forward_kinematics(rotations: Any, positions: Any, parents: Sequence[int]) -> tuple[Any, Any]:
    """World rotations (..., J, 4) and positions (..., J, 3) from local ones; numpy or torch (differentiable).

    Joints of equal depth are processed together, so the cost grows with the hierarchy's depth, not J.
    """
    levels = _fk_levels(tuple(int(p) for p in parents))
    joints, _ = levels[0]
    world_rot, world_pos = [_take(rotations, joints)], [_take(positions, joints)]
    for joints, where in levels[1:]:
        parent_rot, parent_pos = _take(world_rot[-1], where), _take(world_pos[-1], where)
        world_rot.append(quat_mul(parent_rot, _take(rotations, joints)))
        world_pos.append(parent_pos + quat_apply(parent_rot, _take(positions, joints)))
    inverse = np.argsort(np.concatenate([j for j, _ in levels]))
    xp = namespace(rotations, positions)
    return _take(xp.concat(world_rot, axis=-2), inverse), _take(xp.concat(world_pos, axis=-2), inverse)


@lru_cache(maxsize=64)
def _fk_blocks(parents: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, tuple[tuple[int, int, np.ndarray], ...]]:
    """The joints in depth order, the inverse of that order, and per level after the first its (start, stop) in
    that order and its parents' places in the previous level: each level is then a slice, not a gather."""
    levels = _fk_levels(parents)
    order = np.concatenate([joints for joints, _ in levels])
    blocks, start = [], len(levels[0][0])
    for joints, where in levels[1:]:
        blocks.append((start, start + len(joints), where))
        start += len(joints)
    return order, np.argsort(order), tuple(blocks)


def forward_kinematics_matrices(rotations: Any, positions: Any, parents: Sequence[int]) -> tuple[Any, Any]:
    """forward_kinematics on rotation matrices (..., J, 3, 3): world matrices and positions (..., J, 3).

    Each joint's local transform as one homogeneous 4x4 matrix, put in depth order once, so a level of the
    hierarchy costs one gather of its parents and one matrix product (the few joints per array operation of one
    live frame make each operation's overhead the cost).
    """
    xp = namespace(rotations, positions)
    order, inverse, blocks = _fk_blocks(tuple(parents))
    bottom = xp.zeros(tuple(rotations.shape[:-2]) + (1, 4), rotations)
    bottom[..., 0, 3] = 1.0
    local = xp.concat([xp.concat([rotations, positions[..., None]], axis=-1), bottom], axis=-2)[..., order, :, :]
    world = [local[..., : blocks[0][0] if blocks else len(order), :, :]]
    for start, stop, where in blocks:
        world.append(world[-1][..., where, :, :] @ local[..., start:stop, :, :])
    transforms = xp.concat(world, axis=-3)[..., inverse, :, :]
    return transforms[..., :3, :3], transforms[..., :3, 3]


def _compose(
    rot_a: np.ndarray, pos_a: np.ndarray, rot_b: np.ndarray, pos_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Transform a followed (in the child direction) by b: (Ra Rb, pa + Ra pb)."""
    return quat_mul(rot_a, rot_b), pos_a + quat_apply(rot_a, pos_b)


def _nearest_kept(parents: Sequence[int], kept: set[int], j: int) -> int:
    """Nearest ancestor of j that is kept (-1 when none)."""
    p = parents[j]
    while p >= 0 and p not in kept:
        p = parents[p]
    return p


def _varies(values: np.ndarray, reference: np.ndarray) -> bool:
    """Whether an animated channel group deviates from its constant reference."""
    return bool(np.abs(values - reference).max(initial=0.0) > _RIGID_TOLERANCE)


def _folded_channels(
    skeleton: Skeleton, j: int, chain: list[int], rot: np.ndarray, pos: np.ndarray, offset: np.ndarray
) -> tuple[str, ...]:
    """Channels for kept joint j after folding the dropped `chain` above it: add what became animated."""
    own = skeleton.channels[j]
    has_pos = any(c in POSITION_CHANNELS for c in own)
    rot_channels = [c for c in own if c not in POSITION_CHANNELS]
    added_pos = () if has_pos or not _varies(pos, offset) else POSITION_CHANNELS
    added_rot: tuple[str, ...] = ()
    if not rot_channels and _varies(rot[..., 1:], np.zeros(3)):
        donors = [k for k in chain if any(c not in POSITION_CHANNELS for c in skeleton.channels[k])]
        added_rot = (
            tuple(c for c in skeleton.channels[donors[0]] if c not in POSITION_CHANNELS)
            if donors
            else ("Zrotation", "Yrotation", "Xrotation")
        )
    return tuple(added_pos) + own + added_rot


def select_joints(motion: Motion, keep: Sequence[str]) -> Motion:
    """Keep only the named joints (in skeleton order); world transforms of kept joints stay exact.

    A kept joint is reparented to its nearest kept ancestor and the dropped joints' transforms are folded
    into its local rotation/translation; it gains position/rotation channels if those become animated.
    A kept joint whose children were all dropped gets an End Site at its longest dropped child's offset.
    """
    skeleton = motion.skeleton
    kept_idx = sorted({skeleton.index(n) for n in keep})
    if not kept_idx:
        raise GesturecastError("select_joints: no joints to keep")
    kept = set(kept_idx)
    new_index = {j: i for i, j in enumerate(kept_idx)}
    parents, offsets, channels = [], [], []
    rotations, positions = [], []
    for j in kept_idx:
        anchor = _nearest_kept(skeleton.parents, kept, j)
        chain: list[int] = []
        p = skeleton.parents[j]
        while p != anchor:
            chain.append(p)
            p = skeleton.parents[p]
        chain.reverse()
        rot, pos = motion.rotations[:, j], motion.positions[:, j]
        off = skeleton.offsets[j]
        for k in reversed(chain):
            rot, pos = _compose(motion.rotations[:, k], motion.positions[:, k], rot, pos)
            off = skeleton.offsets[k] + off
        parents.append(new_index[anchor] if anchor >= 0 else -1)
        offsets.append(off)
        channels.append(_folded_channels(skeleton, j, chain, rot, pos, off))
        rotations.append(rot)
        positions.append(pos)
    end_sites = [(new_index[j], off) for j, off in skeleton.end_sites if j in kept]
    for j in kept_idx:
        children = skeleton.children(j)
        if children and not any(c in kept for c in children) and not any(e == j for e, _ in skeleton.end_sites):
            longest = max(children, key=lambda c: float(np.linalg.norm(skeleton.offsets[c])))
            end_sites.append((new_index[j], tuple(skeleton.offsets[longest])))
    new_skeleton = Skeleton(
        names=tuple(skeleton.names[j] for j in kept_idx),
        parents=tuple(parents),
        offsets=np.array(offsets),
        channels=tuple(channels),
        end_sites=tuple(sorted(end_sites, key=lambda e: e[0])),
        units=skeleton.units,
        up_axis=skeleton.up_axis,
    )
    return Motion(new_skeleton, np.stack(rotations, axis=1), np.stack(positions, axis=1), motion.fps)


def _pattern_matches(pattern: str, name: str) -> bool:
    """Glob match (case-sensitive), or a full regular-expression match when the pattern starts with 're:'."""
    if pattern.startswith("re:"):
        return re.fullmatch(pattern[3:], name) is not None
    return fnmatch.fnmatchcase(name, pattern)


def joints_matching(skeleton: Skeleton, patterns: Sequence[str]) -> tuple[str, ...]:
    """Names of the joints matched by any pattern (glob like '*End', or 're:<regex>')."""
    for pattern in patterns:
        if pattern.startswith("re:"):
            try:
                re.compile(pattern[3:])
            except re.error as exc:
                raise GesturecastError(f"invalid joint pattern {pattern!r}: {exc}") from None
    return tuple(n for n in skeleton.names if any(_pattern_matches(p, n) for p in patterns))


def drop_joints_matching(motion: Motion, patterns: Sequence[str]) -> Motion:
    """Drop every joint whose name matches a pattern (e.g. FINGER_PATTERNS + END_PATTERNS), exactly."""
    dropped = set(joints_matching(motion.skeleton, patterns))
    return select_joints(motion, [n for n in motion.skeleton.names if n not in dropped])


def restore_plan(subset: Skeleton, full_skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """For `restore_joints`: each kept joint's index in `full_skeleton` (K,) and the folded rest chain (K, 3) that
    its translation loses on the way back."""
    missing = [n for n in subset.names if n not in full_skeleton.names]
    if missing:
        raise GesturecastError(f"restore_joints: joints {missing[:5]} are not in the full skeleton")
    indices = np.array([full_skeleton.index(n) for n in subset.names], dtype=np.int64)
    kept = set(indices.tolist())
    chains = np.zeros((len(indices), 3))
    for i, j in enumerate(indices.tolist()):
        anchor = _nearest_kept(full_skeleton.parents, kept, j)
        rest_chain = np.zeros(3)
        p = full_skeleton.parents[j]
        while p != anchor:
            rest_chain = rest_chain + full_skeleton.offsets[p]
            p = full_skeleton.parents[p]
        chains[i] = rest_chain
    return indices, chains


def restore_joints(motion_subset: Motion, full_skeleton: Skeleton) -> Motion:
    """Put the joints dropped by `select_joints` back at rest (identity rotation, rest offset).

    Kept joints whose parent was dropped get the folded rest chain taken out again, so the result is
    exact when the dropped joints were leaves or whole sub-trees, and at rest otherwise.
    """
    indices, chains = restore_plan(motion_subset.skeleton, full_skeleton)
    frames, count = motion_subset.num_frames, full_skeleton.num_joints
    rotations = np.broadcast_to(quat_identity((1, 1), np.zeros(1)), (frames, count, 4)).copy()
    positions = np.broadcast_to(full_skeleton.offsets, (frames, count, 3)).copy()
    rotations[:, indices] = motion_subset.rotations
    positions[:, indices] = motion_subset.positions - chains
    return Motion(full_skeleton, rotations, positions, motion_subset.fps)


def resample(motion: Motion, fps: float) -> Motion:
    """Resample to `fps`: exact subsampling for integer ratios, else slerp rotations and lerp positions.

    Output frame k is at time k / fps and frames are produced while that time is within the input.
    """
    if not fps > 0:
        raise GesturecastError(f"resample: fps must be positive, got {fps}")
    ratio = motion.fps / fps
    step = round(ratio)
    if step >= 1 and abs(ratio - step) < 1e-9:
        return Motion(motion.skeleton, motion.rotations[::step].copy(), motion.positions[::step].copy(), fps)
    last = motion.num_frames - 1
    count = int(np.floor(last / ratio + 1e-9)) + 1
    source = np.minimum(np.arange(count) * ratio, last)
    lower = np.floor(source).astype(np.int64)
    upper = np.minimum(lower + 1, last)
    weight = (source - lower)[:, None]
    rotations = quat_unroll(motion.rotations, axis=0)
    rot = quat_normalize(quat_slerp(rotations[lower], rotations[upper], weight))
    pos = motion.positions[lower] * (1.0 - weight[..., None]) + motion.positions[upper] * weight[..., None]
    return Motion(motion.skeleton, rot, pos, fps)
