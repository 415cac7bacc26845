"""The hold in pauses: in a short silence a speaker keeps the hands where the last gesture left them and lets them
drift, instead of gesturing on or dropping them; only a long silence brings them down.

Per frame, on the raw pose features (before decoding), from the frame's audio level (model/features/silence.py):
once the silence has lasted START_S, a hold weight rises to 1 over RISE_S; at the first frame of speech it falls
to 0 over RELEASE_S, and after HOLD_S of silence it falls over LET_GO_S, so a long silence ends in the model's own
rest or listening motion. The weight is smoothstepped. The arms' rotations (shoulder, upper arm, forearm and hand
of each side) are a one-pole follower of the model's: each frame they move towards the model's by a share that
is 1 at weight 0 (exactly the model's) and, at full hold, that of a FOLLOW_S time constant, so a held arm drifts
slowly after the model's motion and catches up with it smoothly when speech comes back. The 6-D columns are
followed linearly (decoding orthonormalises them); trunk, head and root are not touched. Offline generation and
the live stream run the same steps in the same order (`PauseHold.apply`), so they stay equal.
"""

from __future__ import annotations

import math

import numpy as np

from gesturecast.model.features.motion_features import FeatureLayout
from gesturecast.model.features.silence import SilenceTracker
from gesturecast.model.features.wrist_lag import arm_chains
from gesturecast.model.geometry.skeleton import Skeleton

#: Silence (s) before the hold begins: the gaps between words are shorter.
START_S = 0.1
#: Seconds the hold weight takes to rise to 1, and to fall to 0 when speech comes back.
RISE_S = 0.15
RELEASE_S = 0.4
#: Seconds of silence the hold lasts at most; after it the weight falls over LET_GO_S.
HOLD_S = 2.0
LET_GO_S = 1.0
#: Time constant (s) with which a fully held arm still follows the model's motion.
FOLLOW_S = 1.5


class PauseHold:
    """The hold of one stream's arms in pauses: `apply` once per frame, in order, with the frame's audio level."""

    def __init__(self, layout: FeatureLayout, skeleton: Skeleton, fps: float) -> None:
        joints = sorted({j for chain in arm_chains(skeleton) for j in chain})
        self._columns = np.array([layout.rotations.start + 6 * j + k for j in joints for k in range(6)], dtype=np.intp)
        self._tracker = SilenceTracker(fps, HOLD_S)
        self._start = round(START_S * fps)
        self._rise, self._release, self._let_go = (1.0 / max(round(s * fps), 1) for s in (RISE_S, RELEASE_S, LET_GO_S))
        self._still = math.exp(-1.0 / (fps * FOLLOW_S))  # the share of the gap a fully held arm keeps each frame
        self._held = np.zeros(len(self._columns))
        self.reset()

    def reset(self) -> None:
        """No silence heard, no hold: the next frame is the model's."""
        self._tracker.reset()
        self._ramp = self.weight = 0.0

    def apply(self, features: np.ndarray, level: float) -> None:
        """One frame: the arms' rotations in `features` (D,) held by this frame's weight (in place)."""
        if not len(self._columns):
            return
        self._tracker.step(level)
        silent = self._tracker.silent_frames
        if silent == 0:
            self._ramp = max(self._ramp - self._release, 0.0)
        elif self._tracker.entered:
            self._ramp = max(self._ramp - self._let_go, 0.0)
        elif silent > self._start:
            self._ramp = min(self._ramp + self._rise, 1.0)
        self.weight = self._ramp * self._ramp * (3.0 - 2.0 * self._ramp)
        model = features[self._columns]
        if self.weight > 0.0:
            keep = self.weight * self._still
            self._held *= keep
            self._held += (1.0 - keep) * model
            features[self._columns] = self._held
        else:
            self._held[:] = model
