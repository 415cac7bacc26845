"""Timing of generated against ground-truth motion: motion beats and their consistency with the audio onsets
(EMAGE's BC), the hand-speed profile, and mean acceleration and jerk."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import librosa
import numpy as np
from scipy.signal import find_peaks

from gesturecast.model.evaluation.metrics import (
    SPEED_EDGES,
    derivative_magnitude,
    hellinger,
    joint_speed,
    nan_mean,
    speed_histogram,
)
from gesturecast.model.features.audio_io import MODEL_SR

BC_SIGMA = 0.3
#: A hand-speed local minimum counts as a motion beat when the speed rises by this much (cm/s) on both sides.
BEAT_PROMINENCE = 5.0


def speed_minima(speed: np.ndarray, fps: float, prominence: float = BEAT_PROMINENCE) -> np.ndarray:
    """Times (s) of the local minima of a speed series (T-1,) (the speed between frames k and k+1 is at (k+0.5)/fps)."""
    minima, _ = find_peaks(-np.asarray(speed, dtype=np.float64), prominence=prominence)
    return (minima + 0.5) / fps


def beat_consistency(onsets: np.ndarray, beats: np.ndarray, sigma: float = BC_SIGMA) -> float:
    """EMAGE's BC: the mean over audio onsets of exp(-d²/2σ²), d = distance to the nearest motion beat (s)."""
    onsets, beats = np.asarray(onsets, dtype=np.float64), np.asarray(beats, dtype=np.float64)
    if onsets.size == 0:
        return math.nan
    if beats.size == 0:
        return 0.0
    distance = np.abs(onsets[:, None] - beats[None, :]).min(axis=1)
    return float(np.mean(np.exp(-(distance**2) / (2.0 * sigma**2))))


def hand_beat_consistency(
    hands: np.ndarray, onsets: np.ndarray, fps: float, sigma: float = BC_SIGMA, prominence: float = BEAT_PROMINENCE
) -> float:
    """BC of hand positions (T, H, 3) in cm: motion beats are each hand's speed minima, BC averaged over hands."""
    speed = joint_speed(hands, fps)
    return float(
        np.mean(
            [beat_consistency(onsets, speed_minima(speed[:, h], fps, prominence), sigma) for h in range(speed.shape[1])]
        )
    )


def audio_onsets(audio: np.ndarray, sr: int = MODEL_SR) -> np.ndarray:
    """Onset times (s) of speech audio (librosa's spectral-flux onset detector, 10 ms hop)."""
    return librosa.onset.onset_detect(y=np.asarray(audio, dtype=np.float32), sr=sr, hop_length=sr // 100, units="time")


@dataclass
class TakeMotion:
    """Decoded motion of one take used by the timing metrics: root-space positions (cm) and audio onsets."""

    truth: np.ndarray
    generated: np.ndarray
    onsets: np.ndarray


def timing_metrics(motions: Sequence[TakeMotion], hands: list[int], fps: float) -> dict[str, Any]:
    """BC (generated, ground truth, ground truth against another take's onsets, and both counting every speed
    minimum as a beat), the hand-speed profile Hellinger distance, and mean acceleration and jerk, over a set of
    takes."""
    if not motions:
        return {"takes": 0}
    bc_gen = [hand_beat_consistency(m.generated[:, hands], m.onsets, fps) for m in motions]
    bc_true = [hand_beat_consistency(m.truth[:, hands], m.onsets, fps) for m in motions]
    shifted = (
        [
            hand_beat_consistency(m.truth[:, hands], other.onsets[other.onsets < len(m.truth) / fps], fps)
            for m, other in zip(motions, list(motions[1:]) + list(motions[:1]))
        ]
        if len(motions) > 1
        else [math.nan]
    )
    speed = {
        k: np.concatenate([joint_speed(getattr(m, k)[:, hands], fps).ravel() for m in motions])
        for k in ("truth", "generated")
    }
    hist = {k: speed_histogram(v, SPEED_EDGES) for k, v in speed.items()}
    bc_g, bc_t = nan_mean(bc_gen), nan_mean(bc_true)
    every_minimum = {
        k: nan_mean([hand_beat_consistency(getattr(m, key)[:, hands], m.onsets, fps, prominence=0.0) for m in motions])
        for k, key in (("generated", "generated"), ("ground_truth", "truth"))
    }

    def mean_derivative(key: str, order: int) -> float:
        return float(np.mean([derivative_magnitude(getattr(m, key), fps, order) for m in motions]))

    return {
        "takes": len(motions),
        "bc_generated": bc_g,
        "bc_ground_truth": bc_t,
        "bc_ratio": bc_g / bc_t if bc_t > 0 else math.nan,
        "bc_ground_truth_mismatched_audio": nan_mean(shifted),
        "bc_every_minimum": every_minimum,
        "hellinger_hand_speed": hellinger(hist["truth"], hist["generated"]),
        "hand_speed_mean": {
            "generated": float(speed["generated"].mean()),
            "ground_truth": float(speed["truth"].mean()),
        },
        "hand_speed_histogram": {
            "edges": SPEED_EDGES.tolist(),
            "generated": hist["generated"].tolist(),
            "ground_truth": hist["truth"].tolist(),
        },
        "acceleration": {"generated": mean_derivative("generated", 2), "ground_truth": mean_derivative("truth", 2)},
        "jerk": {"generated": mean_derivative("generated", 3), "ground_truth": mean_derivative("truth", 3)},
    }
