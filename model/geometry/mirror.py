"""Left-right mirroring of a motion (data augmentation): reflect across the plane normal to the
skeleton's lateral axis and swap the Left*/Right* joints. Exact when the skeleton is symmetric."""

from __future__ import annotations

import numpy as np

from gesturecast.model.geometry.skeleton import Motion


def mirror_pairs(names: tuple[str, ...]) -> np.ndarray:
    """For each joint the index of its mirror twin (Left<->Right in the name), itself when it has none."""
    index = {n: i for i, n in enumerate(names)}
    return np.array([index.get(_swap_sides(n), i) for i, n in enumerate(names)])


def _swap_sides(name: str) -> str:
    """The name with Left and Right exchanged."""
    return name.replace("Left", "\0").replace("Right", "Left").replace("\0", "Right")


def mirror_motion(motion: Motion, lateral_axis: int = 0) -> Motion:
    """The mirrored motion: positions negate the lateral coordinate, rotations R -> M R M
    (quaternion vector part negated except its lateral component), twins swapped."""
    twin = mirror_pairs(motion.skeleton.names)
    flip_pos = np.ones(3)
    flip_pos[lateral_axis] = -1.0
    flip_quat = np.r_[1.0, -flip_pos]
    return Motion(
        motion.skeleton, motion.rotations[:, twin] * flip_quat, motion.positions[:, twin] * flip_pos, motion.fps
    )
