"""Procedural breathing: the motion a still avatar keeps (energy 0 is "only idle and breathing", energy.py).

A breath lasts BREATH_S (drawn per breath, seeded per stream): an inhale over INHALE_SHARE of it and a longer
exhale, each a half cosine, so the curve starts and ends at rest with zero speed. On the inhale the chest pitches
back (PITCH_DEG, the upper chest half as much) and the shoulders (clavicles) rise (SHOULDER_DEG). Joints are found
by Unity humanoid name; those a skeleton lacks are skipped. The rotations are added to the local rotations of the
raw pose features before they are decoded, like the listening layer, about axes fixed in the character's frame at
the rest pose (the rest pose's world rotations turn them into each joint's own frame).
"""

from __future__ import annotations

import math

import numpy as np

from gesturecast.model.features.motion_features import FeatureLayout, axis_vector
from gesturecast.model.geometry.rotations import (
    matrix_to_sixd,
    quat_apply,
    quat_from_axis_angle,
    quat_inv,
    quat_mul,
    quat_to_matrix,
    sixd_to_matrix,
)
from gesturecast.model.geometry.skeleton import Skeleton

#: Seconds from one breath's start to the next one's (uniform, drawn per breath).
BREATH_S = (3.5, 5.0)
#: The part of a breath spent inhaling.
INHALE_SHARE = 0.4
#: The chest's pitch (degrees, drawn per stream) at the top of a breath, and each chest joint's share of it.
PITCH_DEG = (0.5, 1.0)
PITCH_JOINTS = (("Chest", 1.0), ("UpperChest", 0.5))
#: How far the shoulders (clavicles) rise at the top of a breath (degrees, drawn per stream).
SHOULDER_DEG = (1.0, 2.0)
SHOULDER_JOINTS = ("LeftShoulder", "RightShoulder")


def breath_curve(phase: float) -> float:
    """How full the lungs are at `phase` in [0, 1) of a breath: 0 at the start, 1 at the end of the inhale."""
    if phase < INHALE_SHARE:
        return 0.5 - 0.5 * math.cos(math.pi * phase / INHALE_SHARE)
    return 0.5 + 0.5 * math.cos(math.pi * (phase - INHALE_SHARE) / (1.0 - INHALE_SHARE))


def world_rest_rotations(skeleton: Skeleton, rest: np.ndarray) -> np.ndarray:
    """The world rotations (J, 4) of the rest pose's local rotations `rest` (J, 4), the root unturned."""
    world = np.array(rest, dtype=np.float64)
    for joint, parent in enumerate(skeleton.parents):
        if parent >= 0:
            world[joint] = quat_mul(world[parent], rest[joint])
    return world


def breathing_axes(layout: FeatureLayout, skeleton: Skeleton, rest: np.ndarray) -> tuple[list[int], np.ndarray]:
    """The joints breathing moves and, for each, the unit axis in its own frame about which a positive angle is
    the inhale: the chest's pitch back, and each shoulder's turn lifting its child (the upper arm) towards up."""
    up, forward = axis_vector(layout.up_axis), axis_vector(layout.forward_axis)
    world = world_rest_rotations(skeleton, rest)
    names = skeleton.names
    joints: list[int] = []
    axes: list[np.ndarray] = []
    for name, _ in PITCH_JOINTS:
        if name in names:
            joints.append(names.index(name))
            axes.append(np.cross(forward, up))  # turns forward towards up: the chest tips back
    for name in SHOULDER_JOINTS:
        if name in names and names.index(name) in skeleton.parents:
            joint = names.index(name)
            child = skeleton.parents.index(joint)
            along = quat_apply(world[joint], skeleton.offsets[child])
            lift = np.cross(along, up)
            if np.linalg.norm(lift) > 1e-9:
                joints.append(joint)
                axes.append(lift / np.linalg.norm(lift))
    local = [quat_apply(quat_inv(world[joint]), axis) for joint, axis in zip(joints, axes, strict=True)]
    return joints, np.array(local, dtype=np.float64).reshape(-1, 3)


class Breathing:
    """The breathing of one stream, seeded: `apply` it to each frame's raw pose features with a weight. `rest`: the
    rest pose's local rotations (J, 4), which fix the axes; `fps`: the frames of the breath clock per second."""

    def __init__(self, layout: FeatureLayout, skeleton: Skeleton, rest: np.ndarray, fps: float, seed: int = 0) -> None:
        self.layout, self.fps, self.seed = layout, fps, seed
        joints, self.axes = breathing_axes(layout, skeleton, rest)
        self.joints = np.array(joints, dtype=np.intp)
        shares = dict(PITCH_JOINTS)
        self._pitch = np.array([shares.get(skeleton.names[joint], 0.0) for joint in joints])
        self._shoulder = np.array([float(skeleton.names[joint] in SHOULDER_JOINTS) for joint in joints])
        self.reset()

    def reset(self) -> None:
        """Back to the seeded start: the first breath beginning, the same amplitudes and periods again."""
        self._rng = np.random.default_rng([self.seed, 0xB8EA])  # apart from the other layers seeded by `seed`
        self._per_joint = (
            math.radians(self._rng.uniform(*PITCH_DEG)) * self._pitch
            + math.radians(self._rng.uniform(*SHOULDER_DEG)) * self._shoulder
        )
        self._frame = 0
        self._length = self._breath_frames()

    def _breath_frames(self) -> int:
        """The frames of the next breath."""
        return max(round(self._rng.uniform(*BREATH_S) * self.fps), 1)

    def angles(self) -> np.ndarray:
        """This frame's angle (radians) about each joint's axis, then one frame on."""
        if self._frame >= self._length:
            self._frame = 0
            self._length = self._breath_frames()
        fill = breath_curve(self._frame / self._length)
        self._frame += 1
        return self._per_joint * fill

    def apply(self, features: np.ndarray, weight: float) -> None:
        """This frame's breath, times `weight` in (0, 1], on the local rotations of `features` (D,), in place."""
        if not len(self.joints):
            return
        rotations = self.layout.joints(features, self.layout.rotations)  # a view: written through
        delta = quat_to_matrix(quat_from_axis_angle(self.axes, self.angles() * weight))
        rotations[self.joints] = matrix_to_sixd(sixd_to_matrix(rotations[self.joints]) @ delta)
