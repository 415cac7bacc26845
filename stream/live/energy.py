"""The energy control (stillness): how far the joints move from the model's rest pose, 0 (only the rest pose, its
breathing and the root's own motion) to MAX_ENERGY (larger than generated), 1 the motion as the model makes it.

Each joint's local rotation is slerped from its rest rotation towards (energy <= 1) or past (energy > 1) the
generated one, in the raw pose features before they are decoded, so the local and world transforms a frame sends
agree. A change of energy ramps linearly over RAMP_S, so the pose never snaps. Below energy 1 a procedural breath
(breathing.py) is added with weight 1 - energy, so a still avatar still breathes; at energy 1 and above the
features are exactly the scaled ones.
"""

from __future__ import annotations

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.motion_features import FeatureLayout
from gesturecast.model.geometry.rotations import quat_slerp, quat_to_sixd, sixd_to_quat
from gesturecast.model.geometry.skeleton import Skeleton
from gesturecast.stream.live.breathing import Breathing
from gesturecast.stream.wire.ws_protocol import MAX_ENERGY

#: Seconds a change of energy takes to reach its new value.
RAMP_S = 0.3


def check_energy(value: float) -> float:
    """`value` as a float when it is a number in [0, MAX_ENERGY], else GesturecastError (NaN included)."""
    if isinstance(value, bool) or not 0.0 <= float(value) <= MAX_ENERGY:
        raise GesturecastError(f"energy must be a number from 0 to {MAX_ENERGY:g}, got {value}")
    return float(value)


class EnergyRamp:
    """The energy of one stream: `set` a target, `step` once per frame to move towards it over RAMP_S."""

    def __init__(self, fps: float, value: float = 1.0) -> None:
        self._frames = max(int(round(RAMP_S * fps)), 1)
        self.reset(value)

    def reset(self, value: float = 1.0) -> None:
        """Stand at `value` at once, no ramp under way."""
        self.value = self.target = check_energy(value)
        self._rate = 0.0

    def set(self, target: float) -> None:
        """Ramp from the current value to `target` (GesturecastError outside [0, MAX_ENERGY])."""
        self.target = check_energy(target)
        self._rate = abs(self.target - self.value) / self._frames

    def step(self) -> float:
        """One frame of the ramp; returns the energy for this frame."""
        if self.value != self.target:
            delta = self.target - self.value
            self.value = self.target if abs(delta) <= self._rate else self.value + np.copysign(self._rate, delta)
        return self.value


class EnergyScaler:
    """Scales the local joint rotations of raw pose features (D,) about a rest pose's, in place, and below energy 1
    adds the breathing of `skeleton` (seeded by `seed`, one breath clock at `fps`; None: no breathing)."""

    def __init__(
        self,
        layout: FeatureLayout,
        rest_features: np.ndarray,
        *,
        skeleton: Skeleton | None = None,
        fps: float = 30.0,
        seed: int = 0,
    ) -> None:
        self.layout = layout
        self.rest = sixd_to_quat(layout.joints(np.asarray(rest_features, dtype=np.float64), layout.rotations))
        self.breathing = Breathing(layout, skeleton, self.rest, fps, seed) if skeleton is not None else None

    def reset(self) -> None:
        """The breathing back to its seeded start."""
        if self.breathing is not None:
            self.breathing.reset()

    def apply(self, features: np.ndarray, energy: float) -> None:
        """Rotations of `features` moved to rest + energy x (generated - rest), joint by joint, then the breath times
        1 - energy below energy 1 (nothing at all at energy 1)."""
        if energy == 1.0:
            return
        layout = self.layout
        rotations = sixd_to_quat(layout.joints(features, layout.rotations))
        features[layout.rotations] = quat_to_sixd(quat_slerp(self.rest, rotations, energy)).reshape(-1)
        if self.breathing is not None and energy < 1.0:
            self.breathing.apply(features, 1.0 - energy)
