"""Gesture style of the procedural corpus: a vector of named axes in [0, 1], presets, sampling, and measurement.

`measure_style` reads one statistic per axis from any motion of the humanoid skeleton, with no access to the
parameters that made it, so evaluation can compare generated and ground-truth motion on the same scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import find_peaks

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.geometry.rotations import quat_apply, quat_inv, quat_mul
from gesturecast.model.geometry.skeleton import Motion

#: The style axes, each in [0, 1] (0 = the first word of its description, 1 = the second).
AXES = ("extent", "height", "rate", "stroke_speed", "handedness", "symmetry", "posture", "head")
AXIS_DESCRIPTIONS = {
    "extent": "small ↔ large gesture amplitude and reach",
    "height": "low (waist) ↔ high (chest) gesture space",
    "rate": "few ↔ many gestures per prominence",
    "stroke_speed": "slow ↔ fast strokes",
    "handedness": "left ↔ right hand for one-handed gestures",
    "symmetry": "one-handed ↔ mirrored two-handed gestures",
    "posture": "upright (slight back lean) ↔ forward lean / slump",
    "head": "still ↔ active head (nods, drift)",
}
#: The statistic `measure_style` reports for each axis, with its unit.
STATISTICS = {
    "extent": "95th percentile horizontal hand distance from the hips axis (cm)",
    "height": "90th percentile hand height above the hips (cm)",
    "rate": "hand-speed peaks per second (1/s)",
    "stroke_speed": "median hand-speed peak (cm/s)",
    "handedness": "right-hand share of total hand path length (0-1)",
    "symmetry": "cosine similarity of left-right mirrored hand velocities (-1..1)",
    "posture": "mean forward lean of the hips-to-neck line (degrees)",
    "head": "mean head angular speed relative to the upper chest (deg/s)",
}

PRESETS: dict[str, dict[str, float]] = {
    "neutral": dict(
        extent=0.5, height=0.5, rate=0.5, stroke_speed=0.5, handedness=0.6, symmetry=0.35, posture=0.4, head=0.5
    ),
    "calm": dict(
        extent=0.3, height=0.35, rate=0.3, stroke_speed=0.25, handedness=0.6, symmetry=0.3, posture=0.35, head=0.4
    ),
    "energetic": dict(
        extent=0.85, height=0.7, rate=0.9, stroke_speed=0.9, handedness=0.55, symmetry=0.45, posture=0.6, head=0.85
    ),
    "orator": dict(
        extent=0.95, height=0.8, rate=0.6, stroke_speed=0.55, handedness=0.5, symmetry=0.85, posture=0.2, head=0.6
    ),
    "tired": dict(
        extent=0.2, height=0.15, rate=0.2, stroke_speed=0.15, handedness=0.65, symmetry=0.2, posture=0.95, head=0.15
    ),
}
#: The label of styles drawn uniformly rather than around a preset.
RANDOM_LABEL = "random"

_PEAK_HEIGHT = 25.0
_PEAK_PROMINENCE = 15.0
_PEAK_DISTANCE_S = 0.2


@dataclass(frozen=True)
class Style:
    """One point in style space: a value in [0, 1] per axis of AXES."""

    extent: float = 0.5
    height: float = 0.5
    rate: float = 0.5
    stroke_speed: float = 0.5
    handedness: float = 0.5
    symmetry: float = 0.5
    posture: float = 0.5
    head: float = 0.5

    def __post_init__(self) -> None:
        for axis in AXES:
            value = float(getattr(self, axis))
            if not 0.0 <= value <= 1.0:
                raise GesturecastError(f"style axis {axis!r} must be in [0, 1], got {value}")
            object.__setattr__(self, axis, value)

    def vector(self) -> np.ndarray:
        """The values in AXES order."""
        return np.array([getattr(self, a) for a in AXES])

    def as_dict(self) -> dict[str, float]:
        """{axis: value} in AXES order."""
        return {a: getattr(self, a) for a in AXES}

    @classmethod
    def from_vector(cls, values: np.ndarray) -> Style:
        """Inverse of `vector` (values are clipped into [0, 1])."""
        values = np.clip(np.asarray(values, dtype=np.float64), 0.0, 1.0)
        if values.shape != (len(AXES),):
            raise GesturecastError(
                f"a style vector has {len(AXES)} values ({', '.join(AXES)}), got shape {values.shape}"
            )
        return cls(**{a: float(v) for a, v in zip(AXES, values)})


def preset(name: str) -> Style:
    """A named preset style (neutral, calm, energetic, orator, tired)."""
    if name not in PRESETS:
        raise GesturecastError(f"unknown style preset {name!r}; known: {', '.join(PRESETS)}")
    return Style(**PRESETS[name])


def sample_style(rng: np.random.Generator, label: str = RANDOM_LABEL, spread: float = 0.08) -> Style:
    """A style around preset `label` (Gaussian, std `spread`, clipped), or uniform when label is 'random'."""
    if label == RANDOM_LABEL:
        return Style.from_vector(rng.uniform(0.0, 1.0, len(AXES)))
    return Style.from_vector(preset(label).vector() + rng.normal(0.0, spread, len(AXES)))


def _root_frame(motion: Motion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World rotations, world positions, and the inverse facing (yaw-only) quaternion of the hips per frame."""
    rotations, positions = motion.world()
    hips = motion.skeleton.index("Hips")
    forward = quat_apply(rotations[:, hips], np.array([0.0, 0.0, 1.0]))
    yaw = np.arctan2(forward[:, 0], forward[:, 2])
    inverse_yaw = np.stack([np.cos(-yaw / 2), np.zeros_like(yaw), np.sin(-yaw / 2), np.zeros_like(yaw)], -1)
    return rotations, positions, inverse_yaw


def _in_root(motion: Motion, names: tuple[str, ...]) -> np.ndarray:
    """Positions (T, len(names), 3) of joints relative to the hips, in the hips' facing frame."""
    _, positions, inverse_yaw = _root_frame(motion)
    hips = positions[:, motion.skeleton.index("Hips")]
    rel = positions[:, [motion.skeleton.index(n) for n in names]] - hips[:, None]
    return quat_apply(inverse_yaw[:, None], rel)


def _angular_speed(q: np.ndarray, fps: float) -> np.ndarray:
    """Angular speed (rad/s) between consecutive unit quaternions (T, 4) → (T-1,)."""
    dot = np.abs(np.sum(q[1:] * q[:-1], axis=-1))
    return 2.0 * np.arccos(np.clip(dot, 0.0, 1.0)) * fps


def measure_style(motion: Motion) -> dict[str, float]:
    """One statistic per style axis (see STATISTICS) measured from a motion of the humanoid skeleton."""
    if motion.num_frames < 3:
        raise GesturecastError(f"measuring a style needs at least 3 frames, got {motion.num_frames}")
    hands = _in_root(motion, ("LeftHand", "RightHand"))
    velocity = np.diff(hands, axis=0) * motion.fps
    speed = np.linalg.norm(velocity, axis=-1)
    peaks, props = find_peaks(
        speed.sum(axis=1),
        height=_PEAK_HEIGHT,
        prominence=_PEAK_PROMINENCE,
        distance=max(1, int(round(_PEAK_DISTANCE_S * motion.fps))),
    )
    path = speed.sum(axis=0)
    mirrored = velocity[:, 0] * np.array([-1.0, 1.0, 1.0])
    norms = np.sqrt(np.sum(mirrored**2) * np.sum(velocity[:, 1] ** 2))
    neck = _in_root(motion, ("Neck",))[:, 0]
    rotations, _, _ = _root_frame(motion)
    skeleton = motion.skeleton
    head_rel = quat_mul(quat_inv(rotations[:, skeleton.index("UpperChest")]), rotations[:, skeleton.index("Head")])
    return {
        "extent": float(np.mean(np.percentile(np.hypot(hands[..., 0], hands[..., 2]), 95, axis=0))),
        "height": float(np.mean(np.percentile(hands[..., 1], 90, axis=0))),
        "rate": float(len(peaks) / motion.duration),
        "stroke_speed": float(np.median(props["peak_heights"]))
        if len(peaks)
        else float(np.percentile(speed.sum(axis=1), 90)),
        "handedness": float(path[1] / max(path.sum(), 1e-9)),
        "symmetry": float(np.sum(mirrored * velocity[:, 1]) / norms) if norms > 0 else 0.0,
        "posture": float(np.degrees(np.mean(np.arctan2(neck[:, 2], neck[:, 1])))),
        "head": float(np.degrees(np.mean(_angular_speed(head_rel, motion.fps)))),
    }
