"""Motion beats, beat consistency and the timing metrics on hand-made hand motion with known speed minima."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gesturecast.model.evaluation.timing import (
    TakeMotion,
    beat_consistency,
    hand_beat_consistency,
    speed_minima,
    timing_metrics,
)

FPS = 30.0


def _hands_with_minima(times: np.ndarray, duration: float, period: float = 1.5) -> np.ndarray:
    """Two hands (T, 2, 3) moving along x with speed 40·(1 - cos(2π(t - t0)/period))/2: speed minima at
    t0 + k·period."""
    t = np.arange(int(duration * FPS)) / FPS
    t0 = times[0]
    speed = 20.0 * (1.0 - np.cos(2.0 * np.pi * (t - t0) / period))
    x = np.cumsum(speed) / FPS
    hands = np.zeros((len(t), 2, 3))
    hands[:, 0, 0] = x
    hands[:, 1, 0] = -x
    return hands


def test_beat_consistency_exact_values():
    onsets = np.array([1.0, 2.0, 3.0])
    assert beat_consistency(onsets, onsets) == pytest.approx(1.0)
    assert beat_consistency(onsets, onsets + 0.3) == pytest.approx(math.exp(-0.5))
    assert beat_consistency(onsets, np.array([])) == 0.0
    assert math.isnan(beat_consistency(np.array([]), onsets))


def test_hand_speed_minima_on_onsets_score_high_and_shifted_by_half_a_second_low():
    onsets = 1.5 + 1.5 * np.arange(7)
    hands = _hands_with_minima(onsets, 12.0)
    minima = speed_minima(np.linalg.norm(np.diff(hands[:, 0], axis=0), axis=-1) * FPS, FPS)
    np.testing.assert_allclose(minima[(minima > 1.0) & (minima < 11.0)], onsets, atol=0.5 / FPS + 1e-9)
    on = hand_beat_consistency(hands, onsets, FPS)
    shifted = hand_beat_consistency(hands, onsets + 0.5, FPS)
    assert on > 0.99
    assert shifted == pytest.approx(math.exp(-0.25 / 0.18), abs=0.03)
    assert shifted < 0.3


def test_timing_metrics_of_motion_against_itself():
    onsets = 1.5 + 1.5 * np.arange(6)
    hands = _hands_with_minima(onsets, 11.0)
    body = np.concatenate([np.zeros((len(hands), 1, 3)), hands], axis=1)
    moved = body.copy()
    moved[..., 1:, 0] *= 0.5
    result = timing_metrics([TakeMotion(body, body, onsets), TakeMotion(body, moved, onsets)], [1, 2], FPS)
    assert result["bc_ratio"] == pytest.approx(1.0)
    assert result["bc_ground_truth"] > 0.99
    assert result["hand_speed_mean"]["generated"] == pytest.approx(0.75 * result["hand_speed_mean"]["ground_truth"])
    assert 0.0 < result["hellinger_hand_speed"] < 1.0
    same = timing_metrics([TakeMotion(body, body, onsets)], [1, 2], FPS)
    assert same["hellinger_hand_speed"] == pytest.approx(0.0, abs=1e-7)
    assert same["jerk"]["generated"] == same["jerk"]["ground_truth"]
    assert same["bc_every_minimum"]["generated"] == same["bc_every_minimum"]["ground_truth"] > 0.99
