"""Motion metrics shared by evaluation scripts: joint-position error, hand speed, and the Hellinger
distance between speed histograms (the GENEA speed-profile comparison)."""

from __future__ import annotations

import numpy as np

from gesturecast.model.features.motion_features import FeatureLayout, features_to_world
from gesturecast.model.geometry.skeleton import Skeleton


def root_space_positions(features: np.ndarray, layout: FeatureLayout, skeleton: Skeleton, fps: float) -> np.ndarray:
    """Joint positions (T, J, 3) in each frame's root frame (no root drift), skeleton units."""
    return features_to_world(np.asarray(features, dtype=np.float64), layout, skeleton, fps, root_space=True)[1]


def position_error(a: np.ndarray, b: np.ndarray) -> float:
    """Mean Euclidean distance between corresponding joints (..., J, 3)."""
    return float(np.linalg.norm(a - b, axis=-1).mean())


def joint_speed(positions: np.ndarray, fps: float) -> np.ndarray:
    """Per-frame speed (T-1, J) of each joint, units per second."""
    return np.linalg.norm(np.diff(positions, axis=0), axis=-1) * fps


def speed_histogram(speed: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Normalised histogram of speeds over `edges` (the last bin also takes everything above)."""
    counts, _ = np.histogram(np.clip(speed, edges[0], edges[-1] - 1e-9), bins=edges)
    return counts / max(counts.sum(), 1)


def hellinger(p: np.ndarray, q: np.ndarray) -> float:
    """Hellinger distance between two discrete distributions (0 = identical, 1 = disjoint)."""
    return float(np.sqrt(max(0.0, 1.0 - np.sum(np.sqrt(p * q)))))
