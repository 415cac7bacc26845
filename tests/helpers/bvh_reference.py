"""The BVH recorder's per-frame path before it wrote blocks, kept as the reference its bytes are held to: each pose
a one-frame Motion, its dropped joints restored, every joint converted to Euler angles, one row formatted."""

from __future__ import annotations

import numpy as np

from gesturecast.model.geometry.bvh import channel_data
from gesturecast.model.geometry.skeleton import Motion, Skeleton, restore_joints


def reference_format_rows(data: np.ndarray, precision: int) -> str:
    """format_rows as it was: one %-formatting call per row."""
    data = data.copy()
    data[np.abs(data) < 0.5 * 10.0 ** (-precision)] = 0.0
    row = " ".join([f"%.{precision}f"] * data.shape[1])
    return "".join(row % tuple(values) + "\n" for values in data)


def reference_row(
    subset: Skeleton, full: Skeleton, rotations: np.ndarray, positions: np.ndarray, fps: float, precision: int = 5
) -> bytes:
    """The row the per-frame recorder wrote for one pose (J, 4) + (J, 3) of `subset`'s joints."""
    motion = Motion(subset, rotations[None], positions[None], fps)
    return reference_format_rows(channel_data(restore_joints(motion, full)), precision).encode()
