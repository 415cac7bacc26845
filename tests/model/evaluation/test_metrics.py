"""Motion metrics on hand-made inputs with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from gesturecast.model.evaluation.metrics import hellinger, joint_speed, position_error, speed_histogram


def test_position_error_is_mean_distance():
    a = np.zeros((2, 3, 3))
    b = a.copy()
    b[..., 0] = 3.0
    b[..., 1] = 4.0
    assert position_error(a, b) == pytest.approx(5.0)


def test_joint_speed_of_uniform_motion():
    t = np.arange(10)[:, None, None] * np.array([[[1.0, 0.0, 0.0]]])  # 1 unit per frame
    np.testing.assert_allclose(joint_speed(t, fps=30.0), 30.0)


def test_hellinger_bounds():
    edges = np.linspace(0, 10, 11)
    p = speed_histogram(np.array([0.5, 1.5, 1.5, 20.0]), edges)
    assert p.sum() == pytest.approx(1.0) and p[-1] == pytest.approx(0.25)
    assert hellinger(p, p) == pytest.approx(0.0, abs=1e-9)
    q = speed_histogram(np.array([5.5, 6.5]), edges)
    assert hellinger(p, q) == pytest.approx(1.0)
