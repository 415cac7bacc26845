"""Pose features back to motion (the inverse of motion_features.py): local joint transforms, the integrated root,
and world transforms by forward kinematics.

The offline decoding is written once for numpy and torch (differentiable, any leading batch dims), for generation
and for the training losses. Its streaming twins, RootIntegrator and pose_transforms, decode one frame at a time
(of one stream or of a batch of streams) and give the offline results frame for frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from typing import Any

import numpy as np

from gesturecast.model.core.arrays import namespace
from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.motion_features import FeatureLayout, axis_vector, root_mask
from gesturecast.model.geometry.rotations import (
    quat_apply,
    quat_from_axis_angle,
    quat_from_matrix,
    quat_identity,
    quat_mul,
    quat_to_matrix,
    sixd_to_matrix,
)
from gesturecast.model.geometry.skeleton import Motion, Skeleton, forward_kinematics, forward_kinematics_matrices


def _like(reference: Any, *values: Any) -> list[Any]:
    """Values as arrays of `reference`'s kind, dtype and device."""
    xp = namespace(reference)
    converted = list(xp.asarrays(reference, *values)[1:])
    if xp.name == "torch":
        return [v.to(reference) for v in converted]
    return [v.astype(reference.dtype, copy=False) for v in converted]


def features_to_local(features: Any, layout: FeatureLayout, skeleton: Skeleton) -> tuple[Any, Any]:
    """Root-relative local rotations (..., J, 4) and translations (..., J, 3) from features (..., D).

    Joints without position channels take their rest offset (bones keep their length).
    """
    matrices, positions = features_to_local_matrices(features, layout, skeleton)
    return quat_from_matrix(matrices), positions


def features_to_local_matrices(
    features: Any, layout: FeatureLayout, skeleton: Skeleton, rotations: Any = None
) -> tuple[Any, Any]:
    """features_to_local with the rotations as matrices (..., J, 3, 3), for matrix forward kinematics; `rotations`:
    those matrices when the caller has them already (a copy is returned)."""
    if features.shape[-1] != layout.dim or skeleton.num_joints != layout.num_joints:
        raise GesturecastError(
            f"features have {features.shape[-1]} values for {skeleton.num_joints} joints; layout expects {layout.dim}"
        )
    offsets, animated = _like(features, skeleton.offsets, skeleton.position_mask)
    positions = layout.joints(features, layout.positions)
    positions = animated * positions + (1.0 - animated) * offsets
    if rotations is None:
        return local_rotation_matrices(features, layout), positions
    return rotations.copy(), positions


def local_rotation_matrices(features: Any, layout: FeatureLayout) -> Any:
    """The local rotation matrices (..., J, 3, 3) of features (..., D), by Gram-Schmidt of their 6-D columns."""
    return sixd_to_matrix(layout.joints(features, layout.rotations))


def integrate_root(
    features: Any, layout: FeatureLayout, fps: float, initial_root: tuple[Any, Any] | None = None
) -> tuple[Any, Any]:
    """Root rotation (..., T, 4) and position (..., T, 3) integrated from features (..., T, D).

    Frame 0 is `initial_root` = (rotation (..., 4), position (..., 3)), identity at the origin by default;
    frame t turns by its yaw rate / fps, then moves by its velocity / fps in its own frame.
    """
    xp = namespace(features)
    (up,) = _like(features, axis_vector(layout.up_axis))
    velocity = features[..., layout.root_velocity]
    yaw_rate = xp.sum(features[..., layout.root_angular_velocity] * up, axis=-1)
    start = xp.zeros_like(yaw_rate[..., :1])
    yaw = xp.concat([start, xp.cumsum(yaw_rate[..., 1:] / fps, axis=-1)], -1)
    if initial_root is None:
        rot0, pos0 = quat_identity((1,), features), xp.zeros_like(velocity[..., :1, :])
    else:
        rot0, pos0 = _like(features, initial_root[0], initial_root[1])
        rot0, pos0 = rot0[..., None, :], pos0[..., None, :]
    rotation = quat_mul(rot0, quat_from_axis_angle(up, yaw))
    step = quat_apply(rotation[..., 1:, :], velocity[..., 1:, :]) / fps
    moved = xp.concat([xp.zeros_like(step[..., :1, :]), xp.cumsum(step, axis=-2)], -2)
    return rotation, pos0 + moved


class RootIntegrator:
    """Incremental twin of `integrate_root`: frame 0 at identity/origin; frame t turns by its yaw rate / fps,
    then moves by its velocity / fps in its own frame (running sums in the offline cumsum's order). The turn is
    about the fixed up axis, so its quaternion and the rotated velocity are written out in closed form."""

    def __init__(self, layout: FeatureLayout, fps: float) -> None:
        up = axis_vector(layout.up_axis)
        self._up = up
        self._along = np.outer(up, up)  # v @ it: v's part along up
        self._across = -np.cross(np.eye(3), up)  # v @ it: up x v
        self._velocity, self._rate = layout.root_velocity, layout.root_angular_velocity
        self._fps = fps
        self.reset()

    def reset(self) -> None:
        """Back to before frame 0."""
        self._frames = 0
        self._yaw = 0.0
        self._position = np.zeros(3)

    def step(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Root rotation (4,) and position (3,) of the next frame, given its raw features (D,)."""
        rotations, positions = RootIntegrator.step_streams([self], features[None])
        return rotations[0], positions[0]

    @staticmethod
    def step_streams(integrators: Sequence[RootIntegrator], features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`step` of several integrators (of one layout) at once, row r of features (B, D) for integrator r:
        rotations (B, 4) and positions (B, 3), in one batch of array operations."""
        first = integrators[0]
        started = np.array([r._frames > 0 for r in integrators])
        turn = features[:, first._rate] @ first._up / first._fps
        yaw = np.array([r._yaw for r in integrators]) + np.where(started, turn, 0.0)
        rotations = np.empty((len(integrators), 4))
        rotations[:, 0] = np.cos(0.5 * yaw)
        rotations[:, 1:] = np.sin(0.5 * yaw)[:, None] * first._up
        velocity = features[:, first._velocity]
        along = velocity @ first._along
        cos, sin = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        moved = (along + cos * (velocity - along) + sin * (velocity @ first._across)) / first._fps
        positions = np.array([r._position for r in integrators]) + np.where(started[:, None], moved, 0.0)
        for r, y, p in zip(integrators, yaw, positions):
            r._yaw, r._position, r._frames = float(y), p.copy(), r._frames + 1
        return rotations, positions


def _place_roots(
    rotations: Any, positions: Any, root_rot: Any, root_pos: Any, parents: Sequence[int]
) -> tuple[Any, Any]:
    """Re-express the skeleton's root joints from the root frame in the world (blend by mask, no in-place)."""
    (mask,) = _like(rotations, root_mask(parents))
    placed_rot = quat_mul(root_rot[..., None, :], rotations)
    placed_pos = root_pos[..., None, :] + quat_apply(root_rot[..., None, :], positions)
    return mask * placed_rot + (1.0 - mask) * rotations, mask * placed_pos + (1.0 - mask) * positions


def features_to_world(
    features: Any,
    layout: FeatureLayout,
    skeleton: Skeleton,
    fps: float,
    initial_root: tuple[Any, Any] | None = None,
    root_space: bool = False,
) -> tuple[Any, Any]:
    """World joint rotations (..., T, J, 4) and positions (..., T, J, 3) from features (..., T, D) by FK.

    With `root_space` the root is not integrated: results are in each frame's root frame (drift-free,
    for losses and hand-speed statistics). numpy or torch; differentiable in torch.
    """
    rotations, positions = features_to_local(features, layout, skeleton)
    if not root_space:
        root_rot, root_pos = integrate_root(features, layout, fps, initial_root)
        rotations, positions = _place_roots(rotations, positions, root_rot, root_pos, skeleton.parents)
    return forward_kinematics(rotations, positions, skeleton.parents)


def features_to_motion(
    features: np.ndarray,
    layout: FeatureLayout,
    skeleton: Skeleton,
    fps: float,
    initial_root: tuple[np.ndarray, np.ndarray] | None = None,
) -> Motion:
    """A Motion (T frames) from features (T, D), integrating the root from its velocities."""
    features = np.asarray(features, dtype=np.float64)
    rotations, positions = features_to_local(features, layout, skeleton)
    root_rot, root_pos = integrate_root(features, layout, fps, initial_root)
    rotations, positions = _place_roots(rotations, positions, root_rot, root_pos, skeleton.parents)
    return Motion(skeleton, rotations, positions, fps)


@lru_cache(maxsize=64)
def _roots(parents: tuple[int, ...]) -> slice | list[int]:
    """The root joints of a hierarchy: a slice when they come first (they do in a BVH), which indexes a view."""
    roots = [j for j, p in enumerate(parents) if p < 0]
    return slice(0, len(roots)) if roots == list(range(len(roots))) else roots


def pose_transforms(
    features: np.ndarray,
    layout: FeatureLayout,
    skeleton: Skeleton,
    root_rotations: np.ndarray,
    root_positions: np.ndarray,
    local: np.ndarray | None = None,
) -> tuple[np.ndarray, ...]:
    """Streaming twin of `features_to_motion` + FK for B frames: raw features (B, D) and their roots (B, 4), (B, 3)
    -> local rotations (B, J, 4) and positions (B, J, 3), BVH-style (the skeleton's roots placed in the world),
    world rotation matrices (B, J, 3, 3) and positions (B, J, 3), and joint 0 in the root frame (B, 4), (B, 3),
    by matrix FK: one batch of array operations for any B. `local`: the features' local rotation matrices (B, J,
    3, 3) when the caller has them (`local_rotation_matrices`)."""
    roots = _roots(skeleton.parents)
    matrices, positions = features_to_local_matrices(features, layout, skeleton, local)
    base_matrix, base_position = matrices[:, 0].copy(), positions[:, 0].copy()
    root_matrices = quat_to_matrix(root_rotations)[:, None]
    matrices[:, roots] = root_matrices @ matrices[:, roots]
    positions[:, roots] = root_positions[:, None] + (root_matrices @ positions[:, roots, :, None])[..., 0]
    world_matrices, world_positions = forward_kinematics_matrices(matrices, positions, skeleton.parents)
    rotations = quat_from_matrix(np.concatenate([matrices, base_matrix[:, None]], axis=1))
    return rotations[:, :-1], positions, world_matrices, world_positions, rotations[:, -1], base_position
