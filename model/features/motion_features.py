"""Pose features of the paper: root-relative local joint transforms, velocities, root motion.

The layout is the paper's (docs/design.md, "The model").

Per frame, in this order: local translations (3J), local rotations as 6-D (6J), local translational
velocities (3J), local rotational velocities as scaled angle-axis (3J), root translational velocity (3)
and root rotational velocity (3), both in the root's own frame. The root is the ground projection of a
spine joint (ZEGGS `Spine2`) turned about the up axis to the hips' facing; the skeleton's root joints
(the hips) are re-expressed in that frame, so features do not depend on where the character stands or
faces. Facing = the hips' local `forward_axis` projected on the ground; "+z" by default: on the ZEGGS
take the hips' local +Z has a mean cosine of 0.97 (min 0.90) with the shoulder-line forward direction.
Velocities are finite differences times fps; frame 0 repeats frame 1's.

Decoding (features -> local/world transforms, offline and streaming) is in motion_decoding.py.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gesturecast.model.core.arrays import namespace
from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.geometry.rotations import (
    quat_apply,
    quat_from_axis_angle,
    quat_inv,
    quat_log,
    quat_mul,
    quat_to_sixd,
)
from gesturecast.model.geometry.skeleton import Motion, Skeleton

DEFAULT_ROOT_JOINT = "Spine2"
_AXES = {"x": 0, "y": 1, "z": 2}


def axis_vector(axis: str) -> np.ndarray:
    """Unit vector of an axis name such as 'y', '+z' or '-x'."""
    text = axis.strip().lower()
    sign = -1.0 if text.startswith("-") else 1.0
    name = text.lstrip("+-")
    if name not in _AXES:
        raise GesturecastError(f"unknown axis {axis!r}: use x, y or z with an optional sign, e.g. '+z'")
    vector = np.zeros(3)
    vector[_AXES[name]] = sign
    return vector


@dataclass(frozen=True)
class FeatureLayout:
    """Where each feature group lives in a frame's vector, and how the root frame was defined."""

    num_joints: int
    root_joint: str = DEFAULT_ROOT_JOINT
    forward_axis: str = "+z"
    up_axis: str = "y"

    def _block(self, start: int, width: int) -> slice:
        return slice(start, start + width)

    @property
    def positions(self) -> slice:
        """Local translations, joint-major (3J)."""
        return self._block(0, 3 * self.num_joints)

    @property
    def rotations(self) -> slice:
        """Local rotations as 6-D, joint-major (6J)."""
        return self._block(3 * self.num_joints, 6 * self.num_joints)

    @property
    def velocities(self) -> slice:
        """Local translational velocities (3J), units per second."""
        return self._block(9 * self.num_joints, 3 * self.num_joints)

    @property
    def angular_velocities(self) -> slice:
        """Local rotational velocities as scaled angle-axis (3J), radians per second."""
        return self._block(12 * self.num_joints, 3 * self.num_joints)

    @property
    def root_velocity(self) -> slice:
        """Root translational velocity in the root's frame (3)."""
        return self._block(15 * self.num_joints, 3)

    @property
    def root_angular_velocity(self) -> slice:
        """Root rotational velocity as scaled angle-axis in the root's frame (3), about the up axis."""
        return self._block(15 * self.num_joints + 3, 3)

    @property
    def dim(self) -> int:
        """Features per frame: 15J + 6."""
        return 15 * self.num_joints + 6

    def joints(self, features: Any, group: slice) -> Any:
        """A per-joint group of `features` (..., D) reshaped to (..., J, k)."""
        part = features[..., group]
        return part.reshape(tuple(part.shape[:-1]) + (self.num_joints, -1))

    def to_dict(self) -> dict[str, Any]:
        """Plain values for a weights_only checkpoint."""
        return {
            "num_joints": self.num_joints,
            "root_joint": self.root_joint,
            "forward_axis": self.forward_axis,
            "up_axis": self.up_axis,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FeatureLayout:
        """Inverse of `to_dict`."""
        try:
            return cls(
                int(data["num_joints"]), str(data["root_joint"]), str(data["forward_axis"]), str(data["up_axis"])
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise GesturecastError(f"invalid feature layout: {exc}") from None


def pick_root_joint(skeleton: Skeleton, name: str | None = None) -> str:
    """The spine joint whose ground projection is the root: `name` if given (must exist), else 'Spine2'
    (also as a suffix, e.g. 'mixamorig:Spine2'), else the third spine/chest joint (or the last one), else the hips."""
    if name is not None:
        return skeleton.names[skeleton.index(name)]
    wanted = DEFAULT_ROOT_JOINT.lower()
    for joint in skeleton.names:
        if joint.lower() == wanted or joint.lower().endswith(":" + wanted):
            return joint
    spine = [n for n in skeleton.names if "spine" in n.lower() or "chest" in n.lower()]
    return spine[min(2, len(spine) - 1)] if spine else skeleton.names[0]


def _yaw(up: np.ndarray, reference: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Signed angle about `up` from `reference` to `direction` (..., 3), both seen on the ground plane."""
    return np.arctan2(np.cross(reference, direction) @ up, direction @ reference)


def root_trajectory(
    motion: Motion, root_joint: str | None = None, forward_axis: str = "+z"
) -> tuple[np.ndarray, np.ndarray]:
    """Root rotation (T, 4), a turn about the up axis, and root position (T, 3) on the ground."""
    skeleton = motion.skeleton
    up = axis_vector(skeleton.up_axis)
    forward = axis_vector(forward_axis)
    if abs(forward @ up) > 0.5:
        raise GesturecastError(f"forward axis {forward_axis!r} is the up axis {skeleton.up_axis!r}")
    world_rot, world_pos = motion.world()
    facing = quat_apply(world_rot[:, 0], forward)
    rotation = quat_from_axis_angle(up, _yaw(up, forward, facing))
    spine = world_pos[:, skeleton.index(pick_root_joint(skeleton, root_joint))]
    return rotation, spine - (spine @ up)[:, None] * up


def _rate(x: np.ndarray, fps: float) -> np.ndarray:
    """Finite differences along time times fps, frame 0 copying frame 1 (zeros for one frame)."""
    if x.shape[0] < 2:
        return np.zeros_like(x)
    step = (x[1:] - x[:-1]) * fps
    return np.concatenate([step[:1], step], axis=0)


def _angular_rate(q: np.ndarray, fps: float, local: bool) -> np.ndarray:
    """Rotational velocity as scaled angle-axis: log(q_t q_{t-1}^-1) (parent frame) or log(q_{t-1}^-1 q_t)."""
    if q.shape[0] < 2:
        return np.zeros(q.shape[:-1] + (3,))
    step = quat_mul(quat_inv(q[:-1]), q[1:]) if local else quat_mul(q[1:], quat_inv(q[:-1]))
    step = quat_log(step) * fps
    return np.concatenate([step[:1], step], axis=0)


def root_mask(parents: Sequence[int]) -> np.ndarray:
    """(J, 1) float mask of the skeleton's root joints (the joints the root frame re-expresses)."""
    return np.array([[1.0] if p < 0 else [0.0] for p in parents])


def motion_to_features(
    motion: Motion, root_joint: str | None = None, forward_axis: str = "+z"
) -> tuple[np.ndarray, FeatureLayout]:
    """Pose features (T, 15J + 6) float64 of a motion and their layout (see the module docstring)."""
    skeleton = motion.skeleton
    root_name = pick_root_joint(skeleton, root_joint)
    root_rot, root_pos = root_trajectory(motion, root_name, forward_axis)
    inverse = quat_inv(root_rot)[:, None]
    mask = root_mask(skeleton.parents)
    rotations = mask * quat_mul(inverse, motion.rotations) + (1.0 - mask) * motion.rotations
    relative = quat_apply(inverse, motion.positions - root_pos[:, None])
    positions = mask * relative + (1.0 - mask) * motion.positions
    frames = motion.num_frames
    root_velocity = quat_apply(inverse[:, 0], _rate(root_pos, motion.fps))
    root_velocity[:1] = root_velocity[1:2]
    parts = [
        positions.reshape(frames, -1),
        quat_to_sixd(rotations).reshape(frames, -1),
        _rate(positions, motion.fps).reshape(frames, -1),
        _angular_rate(rotations, motion.fps, local=False).reshape(frames, -1),
        root_velocity,
        _angular_rate(root_rot, motion.fps, local=True),
    ]
    layout = FeatureLayout(skeleton.num_joints, root_name, forward_axis, skeleton.up_axis)
    return np.concatenate(parts, axis=1), layout


def rest_pose(frames: np.ndarray, layout: FeatureLayout, quantile: float = 0.1) -> np.ndarray:
    """The data's pose at rest (D,): of the frames (N, D) whose joints move least (the lowest `quantile` of the
    summed local joint speeds), the one nearest their per-dimension median (in units of each dimension's spread),
    its velocities set to zero. Streams start from it, so that a model does not open with a move from the mean
    pose (halfway between rest and gesturing) to rest."""
    frames = np.asarray(frames, dtype=np.float64)
    if frames.ndim != 2 or frames.shape[0] == 0 or frames.shape[1] != layout.dim:
        raise GesturecastError(f"rest pose: need frames (N > 0, {layout.dim}), got {frames.shape}")
    speed = np.linalg.norm(frames[:, layout.velocities].reshape(frames.shape[0], -1, 3), axis=-1).sum(axis=-1)
    still = frames[speed <= np.quantile(speed, quantile)]
    spread = np.maximum(frames.std(axis=0), 1e-6)
    pose = still[np.argmin(np.abs((still - np.median(still, axis=0)) / spread).sum(axis=-1))].copy()
    for block in (layout.velocities, layout.angular_velocities, layout.root_velocity, layout.root_angular_velocity):
        pose[block] = 0.0
    return pose


#: Normalizer.from_data's floor on a dimension's std (data units): a dimension at it did not vary in the data.
STD_FLOOR = 1e-3


@dataclass
class Normalizer:
    """Per-dimension standardisation (x - mean) / std with a floor on std, for numpy and torch."""

    mean: np.ndarray
    std: np.ndarray

    def __post_init__(self) -> None:
        self.mean = np.asarray(self.mean, dtype=np.float64)
        self.std = np.asarray(self.std, dtype=np.float64)
        if self.mean.shape != self.std.shape or self.mean.ndim != 1:
            raise GesturecastError(f"normalizer mean {self.mean.shape} and std {self.std.shape} must be equal 1-D")
        if not (np.isfinite(self.mean).all() and (self.std > 0).all() and np.isfinite(self.std).all()):
            raise GesturecastError("normalizer statistics must be finite with positive std")

    @classmethod
    def from_data(cls, x: Any, floor: float = STD_FLOOR) -> Normalizer:
        """Statistics over all leading dims of x (..., D); std below `floor` (data units) becomes `floor`,
        so constant dimensions (fixed bone offsets, the root's vertical speed) are not blown up."""
        data = np.asarray(x.detach().cpu().numpy() if hasattr(x, "detach") else x, dtype=np.float64)
        data = data.reshape(-1, data.shape[-1])
        if data.shape[0] == 0:
            raise GesturecastError("cannot compute normalisation statistics from no frames")
        return cls(data.mean(axis=0), np.maximum(data.std(axis=0), floor))

    def constant(self, floor: float = STD_FLOOR) -> np.ndarray:
        """(D,) bool: the dimensions whose std is at the floor, which held one value throughout the data."""
        return self.std <= floor * (1.0 + 1e-9)

    def _stats(self, x: Any) -> tuple[Any, Any, Any]:
        xp = namespace(x)
        x, mean, std = xp.asarrays(x, self.mean, self.std)
        if xp.name == "numpy":
            mean, std = mean.astype(x.dtype), std.astype(x.dtype)
        return x, mean, std

    def apply(self, x: Any) -> Any:
        """Normalised copy of x (..., D)."""
        x, mean, std = self._stats(x)
        return (x - mean) / std

    def invert(self, x: Any) -> Any:
        """Undo `apply`."""
        x, mean, std = self._stats(x)
        return x * std + mean

    def to_dict(self) -> dict[str, list[float]]:
        """Plain lists for a weights_only checkpoint."""
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Normalizer:
        """Inverse of `to_dict`."""
        try:
            return cls(np.asarray(data["mean"]), np.asarray(data["std"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise GesturecastError(f"invalid normalizer statistics: {exc}") from None
