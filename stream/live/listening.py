"""The listening state: after ENTER_S of silence the avatar nods now and then and shifts its weight slowly instead
of freezing, and it leaves that state on the first frame of speech.

Silence is per frame, from the audio level the generator already computes, by the gate of
model/features/silence.py (a fixed level, or a margin over the room's noise floor).

The motion is a seeded procedural layer, restarted at each entry: a nod (a smooth pitch of the neck and head, down
and back in NOD_S) every NOD_EVERY_S, and a sway (a roll of the hips with the spine rolling back by as much, so the
chest stays upright) of period SWAY_PERIOD_S. It is added to the local rotations of the raw pose features before
they are decoded, like the energy control, scaled by a blend weight that ramps in over FADE_IN_S and out over
FADE_OUT_S (smoothstepped, so nothing snaps). At weight 0 the features are not touched, so a speaking avatar's
poses are exactly the model's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from gesturecast.model.features.motion_features import FeatureLayout, axis_vector
from gesturecast.model.features.silence import SilenceTracker
from gesturecast.model.geometry.rotations import matrix_to_sixd, quat_from_axis_angle, quat_to_matrix, sixd_to_matrix

#: Seconds of continuous silence after which the stream is listening.
ENTER_S = 5.0
#: Seconds the blend weight takes to rise to 1 on entering, and to fall to 0 on leaving.
FADE_IN_S = 1.0
FADE_OUT_S = 0.25
#: Seconds from entering to the first nod, and from one nod's start to the next one's (uniform ranges).
FIRST_NOD_S = (1.0, 2.0)
NOD_EVERY_S = (2.0, 5.0)
#: Length of a nod (s), its pitch in degrees (neck and head together; positive tips the face down), the neck's share.
NOD_S = 0.6
NOD_DEG = (3.0, 5.0)
NECK_SHARE = 0.4
#: Period (s) and amplitude (degrees) of the weight shift's hips roll; the spine counter-rotates by as much.
SWAY_PERIOD_S = (6.0, 10.0)
SWAY_DEG = (1.0, 2.0)
#: The joints moved, by Unity humanoid name (absent ones are skipped).
NOD_JOINTS = ("Neck", "Head")
SWAY_JOINTS = ("Hips", "Spine")


class ListeningBlend:
    """How much of the listening motion a frame gets: a linear ramp up over FADE_IN_S while listening and down over
    FADE_OUT_S when not, smoothstepped."""

    def __init__(self, fps: float) -> None:
        self._up = 1.0 / max(round(FADE_IN_S * fps), 1)
        self._down = 1.0 / max(round(FADE_OUT_S * fps), 1)
        self.reset()

    def reset(self) -> None:
        """Weight 0."""
        self.ramp = self.weight = 0.0

    def step(self, listening: bool) -> float:
        """One frame; returns the weight in [0, 1]."""
        self.ramp = min(self.ramp + self._up, 1.0) if listening else max(self.ramp - self._down, 0.0)
        self.weight = self.ramp * self.ramp * (3.0 - 2.0 * self.ramp)
        return self.weight


class ListeningMotion:
    """The nods and the weight shift of one stream, seeded; `start` at each entry, then `angles` once a frame."""

    def __init__(self, layout: FeatureLayout, names: Sequence[str], fps: float, seed: int = 0) -> None:
        self.fps, self.seed = fps, seed
        up, forward = axis_vector(layout.up_axis), axis_vector(layout.forward_axis)
        pitch, roll = np.cross(up, forward), forward  # a positive pitch turns forward towards -up: the face down
        wanted = [(name, pitch) for name in NOD_JOINTS] + [(name, roll) for name in SWAY_JOINTS]
        present = [(names.index(name), name, axis) for name, axis in wanted if name in names]
        self.joints = np.array([index for index, _, _ in present], dtype=np.intp)
        self.axes = np.array([axis for _, _, axis in present]).reshape(-1, 3)
        self._nod = np.array([_nod_share(name) for _, name, _ in present])
        self._sway = np.array([{"Hips": 1.0, "Spine": -1.0}.get(name, 0.0) for _, name, _ in present])
        self._nod_frames = max(round(NOD_S * fps), 1)
        self.out = np.zeros(len(present))
        self.reset()

    def reset(self) -> None:
        """Back to the seeded start (the same seed gives the same nods and sways again)."""
        self._rng = np.random.default_rng(self.seed)
        self.start()

    def start(self) -> None:
        """Begin a listening episode: clock at 0, a new sway and the first nod drawn."""
        self._frame = 0
        self._sway_rate = 2.0 * math.pi / (self._rng.uniform(*SWAY_PERIOD_S) * self.fps)
        self._sway_rad = math.radians(self._rng.uniform(*SWAY_DEG)) * (1.0 if self._rng.random() < 0.5 else -1.0)
        self._nod_start = round(self._rng.uniform(*FIRST_NOD_S) * self.fps)
        self._nod_rad = math.radians(self._rng.uniform(*NOD_DEG))

    def angles(self) -> np.ndarray:
        """This frame's angle (radians) about each joint's axis (`out`, in place), then one frame on."""
        into = self._frame - self._nod_start
        if into >= self._nod_frames:
            self._nod_start += round(self._rng.uniform(*NOD_EVERY_S) * self.fps)
            self._nod_rad = math.radians(self._rng.uniform(*NOD_DEG))
            into = self._frame - self._nod_start
        nod = self._nod_rad * math.sin(math.pi * into / self._nod_frames) ** 2 if into >= 0 else 0.0
        sway = self._sway_rad * math.sin(self._sway_rate * self._frame)
        np.multiply(self._nod, nod, out=self.out)
        self.out += sway * self._sway
        self._frame += 1
        return self.out


def _nod_share(name: str) -> float:
    """The part of a nod's pitch a joint takes: the neck NECK_SHARE, the head the rest, others none."""
    return {"Neck": NECK_SHARE, "Head": 1.0 - NECK_SHARE}.get(name, 0.0)


class ListeningLayer:
    """One stream's listening state and motion: `step` every frame with its audio level, then `apply` to its raw
    pose features (D,) before they are decoded."""

    def __init__(self, layout: FeatureLayout, names: Sequence[str], fps: float, seed: int = 0) -> None:
        self.layout = layout
        self.tracker = SilenceTracker(fps, ENTER_S)
        self.blend = ListeningBlend(fps)
        self.motion = ListeningMotion(layout, names, fps, seed)

    def reset(self) -> None:
        """Not listening, weight 0, the motion at its seeded start."""
        self.tracker.reset()
        self.blend.reset()
        self.motion.reset()

    @property
    def listening(self) -> bool:
        """Whether the stream is in the listening state at the last frame stepped."""
        return self.tracker.entered

    @property
    def weight(self) -> float:
        """The blend weight of the last frame stepped, 0 (no listening motion) to 1."""
        return self.blend.weight

    def step(self, level: float) -> float:
        """One frame of the state from its audio level (dBFS); returns the blend weight. A new episode's motion
        starts when the weight leaves 0."""
        was = self.blend.weight
        weight = self.blend.step(self.tracker.step(level))
        if was == 0.0 and weight > 0.0:
            self.motion.start()
        return weight

    def apply(self, features: np.ndarray) -> None:
        """The listening motion of this frame, times the weight, on the local rotations of `features`, in place
        (nothing at all at weight 0)."""
        if self.blend.weight == 0.0 or not len(self.motion.joints):
            return
        angles = self.motion.angles() * self.blend.weight
        rotations = self.layout.joints(features, self.layout.rotations)  # a view: written through
        delta = quat_to_matrix(quat_from_axis_angle(self.motion.axes, angles))
        rotations[self.motion.joints] = matrix_to_sixd(sixd_to_matrix(rotations[self.motion.joints]) @ delta)
