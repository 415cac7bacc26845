"""Unity's coordinates, both ways: the project's right-handed Y-up frame (w, x, y, z quaternions) to Unity's
left-handed Y-up frame (x, y, z, w quaternions) by mirroring the X axis, and back. VMC speaks Unity's."""

from __future__ import annotations

import numpy as np

#: Unity position = project position * POSITION_SIGNS (the X mirror; its own inverse).
POSITION_SIGNS = np.array([-1.0, 1.0, 1.0])
#: Unity quaternion = project quaternion[..., TO_XYZW] * QUATERNION_SIGNS: reorder w,x,y,z to x,y,z,w, then the
#: X mirror, which keeps the rotation's x and w and negates y and z.
TO_XYZW = [1, 2, 3, 0]
QUATERNION_SIGNS = np.array([1.0, -1.0, -1.0, 1.0])
_TO_WXYZ = [3, 0, 1, 2]


def to_unity_positions(positions: np.ndarray) -> np.ndarray:
    """Right-handed Y-up positions (..., 3) to Unity's left-handed Y-up: mirror the X axis, (-x, y, z)."""
    return np.asarray(positions) * POSITION_SIGNS


def from_unity_positions(positions: np.ndarray) -> np.ndarray:
    """Unity positions (..., 3) back to right-handed Y-up (the mirror undone: it is its own inverse)."""
    return np.asarray(positions) * POSITION_SIGNS


def to_unity_quaternions(quaternions_wxyz: np.ndarray) -> np.ndarray:
    """Right-handed w,x,y,z quaternions (..., 4) to Unity x,y,z,w under the X mirror: (x, -y, -z, w)."""
    return np.asarray(quaternions_wxyz)[..., TO_XYZW] * QUATERNION_SIGNS


def from_unity_quaternions(quaternions_xyzw: np.ndarray) -> np.ndarray:
    """Unity x,y,z,w quaternions (..., 4) back to right-handed w,x,y,z: (w, x, -y, -z)."""
    return (np.asarray(quaternions_xyzw) * QUATERNION_SIGNS)[..., _TO_WXYZ]
