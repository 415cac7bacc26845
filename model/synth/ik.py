"""Analytic two-bone inverse kinematics (arms and legs of the procedural motion), vectorised over frames."""

from __future__ import annotations

import numpy as np

REACH = 0.985


def _frame(a: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Rotation matrices (T, 3, 3) with columns a, h, a × h (a, h orthonormal)."""
    return np.stack([a, h, np.cross(a, h)], axis=-1)


def _unit(v: np.ndarray) -> np.ndarray:
    """Normalise the last axis."""
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def two_bone_ik(
    root: np.ndarray,
    target: np.ndarray,
    lengths: tuple[float, float],
    pole: np.ndarray,
    rest_dir: np.ndarray,
    rest_hinge: np.ndarray,
    reach: float = REACH,
    soft: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """World rotation matrices (T, 3, 3) of the upper and lower bone reaching from root toward target.

    The middle joint bends toward `pole` (T, 3); the bones' rest direction and hinge axis define the rest frame,
    so the lower bone's local rotation is a pure hinge. Targets are pulled within `reach` of full extension; past
    `soft` of the reach they approach it smoothly, so the middle joint never snaps straight.
    """
    l1, l2 = lengths
    offset = target - root
    limit, knee = reach * (l1 + l2), soft * reach * (l1 + l2)
    distance = np.linalg.norm(offset, axis=-1)
    if soft < 1.0:
        distance = np.where(
            distance > knee, knee + (limit - knee) * np.tanh((distance - knee) / (limit - knee)), distance
        )
    distance = np.clip(distance, 0.3 * (l1 + l2), limit)
    u = _unit(offset)
    v = _unit(pole - np.sum(pole * u, axis=-1, keepdims=True) * u)
    cos_a = np.clip((l1**2 + distance**2 - l2**2) / (2.0 * l1 * distance), -1.0, 1.0)
    elbow = root + l1 * (cos_a[:, None] * u + np.sqrt(1.0 - cos_a**2)[:, None] * v)
    hand = root + distance[:, None] * u
    hinge = _unit(np.cross(v, u))
    rest = _frame(np.broadcast_to(rest_dir, u.shape), np.broadcast_to(rest_hinge, u.shape))
    upper = _frame(_unit(elbow - root), hinge) @ np.swapaxes(rest, -1, -2)
    lower = _frame(_unit(hand - elbow), hinge) @ np.swapaxes(rest, -1, -2)
    return upper, lower
