"""The drift of the arms: a speaker's hand never stops dead between strokes, it wanders by a few centimetres. The
model cannot predict that wander from the audio, so it learns its average, none: between its strokes the hands
stand still (on the ZEGGS 067 speech 46 % of its frames move slower than 10 cm/s, against 16 % of the speaker's:
docs/evaluation.md).

Per frame, on the raw pose features (before decoding), for each side whose skeleton has an arm chain
(model/features/wrist_lag.py `arm_chains`): the upper arm's and the forearm's local rotations are pre-multiplied by
small rotations whose rotation vectors are seeded aperiodic noise (white noise through two one-pole low-passes of
time constant SMOOTH_S, scaled to unit RMS) times UPPER_DEG and FOREARM_DEG. The noise is scaled by a gate that
follows the audio: 1 while speaking, SILENT_SHARE in silence (model/features/silence.py's gate, which the hold in
pauses reads too), moving with time constant GATE_S, so the hands calm
down in pauses as a speaker's do. Nothing grows with time (a few numbers of state per side). Offline generation and
the live stream run the same steps in the same order with the same seed (`ArmDrift.apply`), so they stay equal.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from gesturecast.model.features.motion_features import FeatureLayout
from gesturecast.model.features.silence import SilenceTracker
from gesturecast.model.features.wrist_lag import arm_chains, rotation_of, stack_rows, turn_sixd
from gesturecast.model.geometry.skeleton import Skeleton

#: RMS drift angle (degrees, per axis) of the upper arm about the shoulder and of the forearm about the elbow.
UPPER_DEG = 3.5
FOREARM_DEG = 5.0
#: How many one-pole low-passes the noise goes through, and the time constant (s) of each: the drift's slowness.
POLES = 4
SMOOTH_S = 0.12
#: The gate's value in silence, and its time constant (s).
SILENT_SHARE = 0.4
GATE_S = 0.3
#: Offset of the drift's noise seed from the stream's seed (its own draws, apart from the choices').
SEED_OFFSET = 104729


def _unit_rms_gain(alpha: float, poles: int) -> float:
    """1 / the RMS of `poles` cascaded one-pole low-passes (share `alpha` per step) driven by unit white noise."""
    steps = int(20.0 * poles / alpha) + 1
    one = alpha * (1.0 - alpha) ** np.arange(steps)
    response = one
    for _ in range(poles - 1):
        response = np.convolve(response, one)[:steps]
    return 1.0 / math.sqrt(float(np.sum(response**2)))


class ArmDrift:
    """The drift of one stream's arms: `apply` once per frame, in order, with the frame's audio level (dBFS)."""

    def __init__(self, layout: FeatureLayout, skeleton: Skeleton, fps: float, seed: int) -> None:
        chains = arm_chains(skeleton)
        self._slots = np.array(
            [
                [layout.rotations.start + 6 * j + np.arange(6) for j in (upper, forearm)]
                for _, upper, forearm, _ in chains
            ],
            dtype=np.intp,
        ).reshape(-1, 6)
        self._angles = np.radians(np.tile([UPPER_DEG, FOREARM_DEG], len(chains)))[:, None]
        self._alpha = 1.0 - math.exp(-1.0 / (fps * SMOOTH_S))
        self._gain = _unit_rms_gain(self._alpha, POLES)
        self._gate_alpha = 1.0 - math.exp(-1.0 / (fps * GATE_S))
        self._seed = seed
        self._tracker = SilenceTracker(fps, 0.0)  # only whether this frame is silent is read, not how long
        self.reset()

    def reset(self) -> None:
        """Back to the first frame of the seed: no drift yet, the noise drawn anew from its start."""
        self._rng = np.random.default_rng(self._seed + SEED_OFFSET)
        self._poles = np.zeros((POLES, len(self._slots), 3))
        self._tracker.reset()
        self.gate = SILENT_SHARE

    def apply(self, features: np.ndarray, level: float, scale: float = 1.0) -> None:
        """One frame: the upper arms and forearms in `features` (D,) turned by this frame's drift times `scale` (a
        stream's energy: none at 0, where its joints rest), in place."""
        ArmDrift.apply_many([self], features[None], [level], [scale])

    @staticmethod
    def apply_many(
        drifts: Sequence[ArmDrift], features: np.ndarray, levels: Sequence[float], scales: Sequence[float]
    ) -> None:
        """`apply` of several streams' drift (of one layout) at once, row r of `features` (B, D) for drift r with
        level r and scale r: each stream draws its own noise, the filters and turns run as one batch."""
        first = drifts[0]
        if not len(first._slots):
            return
        for drift, level in zip(drifts, levels):
            drift._tracker.step(level)
            target = SILENT_SHARE if drift._tracker.silent_frames else 1.0
            drift.gate += drift._gate_alpha * (target - drift.gate)
        previous = stack_rows([drift._rng.standard_normal(first._poles.shape[1:]) for drift in drifts])
        poles = stack_rows([drift._poles for drift in drifts])  # (B, POLES, N, 3)
        for pole in range(POLES):
            poles[:, pole] += first._alpha * (previous - poles[:, pole])
            previous = poles[:, pole]
        for k, drift in enumerate(drifts):
            drift._poles = poles[k]
        size = np.array([first._gain * drift.gate * scale for drift, scale in zip(drifts, scales)])[:, None, None]
        turn_sixd(features, first._slots, rotation_of(previous * size * first._angles))
