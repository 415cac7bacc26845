"""Which hand moves, per segment of frames: the right arm's share of both arms' turning, read from pose features.

The choice latent's posterior learns what it can of a segment, but which hand a one-handed gesture uses is a
choice the generator only weakly expressed through it, so a model with `generator.hand_choice` is also given this
measured value as the last entry of its choice vector (model/nets/choices.py): in training the target segment's, live
a draw from the prior of the style or of the exemplar clip's own segments. It is written once for numpy and torch
(`namespace`), so the posterior in training and the exemplar's reading at inference are the same arithmetic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from gesturecast.model.core.arrays import namespace
from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.motion_features import FeatureLayout, Normalizer

#: The arm joints whose turning is measured, after their Left/Right prefix (upper arm and forearm move the wrist).
HAND_JOINTS = ("UpperArm", "LowerArm")
#: Feature dimensions read per side: three angular-velocity components per joint.
HAND_DIMS = 3 * len(HAND_JOINTS)
#: The share's distance from an even 0.5 is multiplied by this, so a one-handed segment (share near 0.1 or 0.9) lies
#: about as far from 0 as the learned choices' unit-scale values.
HAND_GAIN = 4.0
#: Turning (rad/s summed over a segment's frames) added to each side, so a still segment reads as even.
STILL = 1e-2
#: Log variance of the measured share in the choice posterior (a measurement, not a guess: small, but not zero, so
#: the KL towards the prior stays finite).
HAND_LOGVAR = math.log(0.01)


def hand_feature_dims(names: Sequence[str], layout: FeatureLayout) -> np.ndarray:
    """(2, HAND_DIMS) int64: the angular-velocity feature indices of the left (row 0) and right (row 1) arm joints
    of a skeleton with these joint `names`; GesturecastError names the joints it lacks."""
    wanted = [f"{side}{joint}" for side in ("Left", "Right") for joint in HAND_JOINTS]
    missing = [name for name in wanted if name not in names]
    if missing:
        raise GesturecastError(f"hand choice needs the arm joints {', '.join(missing)}, which the skeleton lacks")
    start = layout.angular_velocities.start
    columns = [start + 3 * list(names).index(name) + axis for name in wanted for axis in range(3)]
    return np.asarray(columns, dtype=np.int64).reshape(2, HAND_DIMS)


def hand_reading(
    names: Sequence[str], layout: FeatureLayout, norm: Normalizer
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where `segment_hand_share` reads a skeleton's hands: the feature indices (2, HAND_DIMS) and the motion
    normaliser's mean and std there (float32)."""
    dims = hand_feature_dims(names, layout)
    return dims, norm.mean[dims].astype(np.float32), norm.std[dims].astype(np.float32)


def segment_hand_share(features: Any, dims: Any, mean: Any, std: Any, segment: int) -> Any:
    """Normalised pose features (..., T, D) -> (..., ceil(T / segment)): per segment, HAND_GAIN * (right share of
    the two arms' summed angular speed - 0.5). `dims` (2, HAND_DIMS) from `hand_feature_dims`; `mean` and `std`
    (2, HAND_DIMS) are the normaliser's statistics of those dimensions. The last segment may be shorter."""
    if segment < 1:
        raise GesturecastError(f"segment must be >= 1 frame, got {segment}")
    xp = namespace(features, mean, std)
    features, mean, std = xp.asarrays(features, mean, std)
    speeds = _speed_by_side(features[..., dims] * std + mean, xp)
    frames = speeds.shape[-2]
    count = -(-frames // segment)
    if count * segment > frames:
        padding = xp.zeros((*speeds.shape[:-2], count * segment - frames, 2), like=speeds)
        speeds = xp.concat([speeds, padding], axis=-2)
    pooled = xp.sum(speeds.reshape(*speeds.shape[:-2], count, segment, 2), axis=-2) + STILL
    return HAND_GAIN * (pooled[..., 1] / (pooled[..., 0] + pooled[..., 1]) - 0.5)


def _speed_by_side(raw: Any, xp: Any) -> Any:
    """Raw angular velocities (..., T, 2, HAND_DIMS) -> each side's summed joint angular speed (..., T, 2)."""
    turning = raw.reshape(*raw.shape[:-1], len(HAND_JOINTS), 3)
    return xp.sum(xp.sqrt(xp.sum(turning * turning, axis=-1)), axis=-1)
