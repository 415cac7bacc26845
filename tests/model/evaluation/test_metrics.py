"""Motion statistics on hand-made inputs with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gesturecast.model.evaluation.metrics import (
    derivative_magnitude,
    hellinger,
    joint_speed,
    pairwise_spread,
    pca_2d,
    pearson_r,
    position_error,
    speed_histogram,
)

FPS = 30.0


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


def test_pearson_r_identical_negated_and_constant():
    a = np.array([1.0, 3.0, 2.0, 7.0])
    assert pearson_r(a, a) == pytest.approx(1.0)
    assert pearson_r(a, -2.0 * a + 1.0) == pytest.approx(-1.0)
    assert math.isnan(pearson_r(a, np.ones(4)))
    assert math.isnan(pearson_r(a[:2], a[:2]))


def test_jerk_and_acceleration_of_known_polynomials():
    t = np.arange(60) / FPS
    cubic = np.zeros((60, 2, 3))
    cubic[..., 1] = t[:, None] ** 3
    assert derivative_magnitude(cubic, FPS, 3) == pytest.approx(6.0)
    square = np.zeros((60, 1, 3))
    square[:, 0, 2] = 5.0 * t**2
    assert derivative_magnitude(square, FPS, 2) == pytest.approx(10.0)


def test_pairwise_spread_and_pca():
    base = np.zeros((10, 4, 3))
    other = base + np.array([3.0, 4.0, 0.0])
    assert pairwise_spread(np.stack([base, other])) == pytest.approx(5.0)
    assert pairwise_spread(np.stack([base, other, base])) == pytest.approx(10.0 / 3.0)
    rng = np.random.default_rng(0)
    line = np.outer(rng.normal(size=20), rng.normal(size=8)) + 1e-6 * rng.normal(size=(20, 8))
    projection, share = pca_2d(line)
    assert projection.shape == (20, 2) and share[0] > 0.999
