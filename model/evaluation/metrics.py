"""Pure statistics on motion arrays shared by the evaluation and the scripts: joint-position error, joint speed
and its histogram with the Hellinger distance (the GENEA speed-profile comparison), derivatives, spread, PCA."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from gesturecast.model.features.motion_decoding import features_to_world
from gesturecast.model.features.motion_features import FeatureLayout
from gesturecast.model.geometry.skeleton import Skeleton

#: Hand-speed histogram bins (cm/s): 5 cm/s wide from 0 to 150, the last bin takes everything above.
SPEED_EDGES = np.linspace(0.0, 150.0, 31)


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


def pearson_r(a: Sequence[float], b: Sequence[float]) -> float:
    """Pearson correlation of two equally long series; NaN with fewer than 3 values or a constant series."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.size < 3 or a.std() < 1e-12 or b.std() < 1e-12:
        return math.nan
    return float(np.corrcoef(a, b)[0, 1])


def nan_mean(values: Sequence[float]) -> float:
    """Mean of the finite values; NaN when there are none."""
    finite = [v for v in values if math.isfinite(v)]
    return float(np.mean(finite)) if finite else math.nan


def derivative_magnitude(positions: np.ndarray, fps: float, order: int) -> float:
    """Mean magnitude of the order-th time derivative (finite differences) of positions (T, J, 3):
    2 = acceleration, 3 = jerk (units/s², units/s³)."""
    return float(np.linalg.norm(np.diff(positions, n=order, axis=0) * fps**order, axis=-1).mean())


def pairwise_spread(positions: np.ndarray) -> float:
    """Mean joint distance between every pair of variations (V, T, J, 3) of the same speech."""
    count = positions.shape[0]
    if count < 2:
        return math.nan
    distance = np.linalg.norm(positions[:, None] - positions[None, :], axis=-1).mean(axis=(2, 3))
    return float(distance[np.triu_indices(count, 1)].mean())


def pca_2d(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Projection (N, 2) of rows on their first two principal components, and those components' variance shares."""
    centred = np.asarray(x, dtype=np.float64) - np.mean(x, axis=0)
    _, singular, vt = np.linalg.svd(centred, full_matrices=False)
    variance = singular**2
    share = variance[:2] / max(variance.sum(), 1e-12)
    projection = centred @ vt[:2].T
    if projection.shape[1] < 2:
        projection = np.pad(projection, ((0, 0), (0, 2 - projection.shape[1])))
        share = np.pad(share, (0, 2 - share.size))
    return projection, share
