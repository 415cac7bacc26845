"""The stability run's looped speech and the minute it compares with the first."""

from __future__ import annotations

import numpy as np

from gesturecast.model.evaluation.stability import loop_periods, looped_features, matching_minute


def test_stability_compares_minutes_that_hear_the_same_audio() -> None:
    assert matching_minute(60, 19) == 57 and matching_minute(60, 20) == 40 and matching_minute(20, 19) == 19
    assert matching_minute(2, 19) is None and matching_minute(60, 0) is None
    takes = [np.arange(1900 * 2, dtype=float).reshape(1900, 2), np.zeros((1000, 2))]  # 1.6 min of "features"
    looped = looped_features(takes, 5 * 1800, 1800)
    assert looped.shape == (9000, 2)
    np.testing.assert_array_equal(looped[1800:3600], looped[:1800])  # cut to one whole minute, then repeated
    np.testing.assert_array_equal(looped_features([np.ones((100, 2))], 250, 1800), np.ones((250, 2)))  # under a minute
    long = [np.arange(20 * 1800, dtype=float).reshape(-1, 1)]  # 20 minutes of speech, a 6-minute run
    assert loop_periods(long, 6 * 1800, 1800) == 3 and loop_periods(takes, 6 * 1800, 1800) == 1
    np.testing.assert_array_equal(looped_features(long, 6 * 1800, 1800)[3 * 1800 :], long[0][: 3 * 1800])
