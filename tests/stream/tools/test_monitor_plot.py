"""The monitor's `--plot` PNG: the file decodes, has the layout's size, and draws each curve where its values say."""

from __future__ import annotations

import numpy as np
import pytest

from gesturecast.model.core.png import encode_png
from gesturecast.stream.tools.monitor import plot_height, plot_image
from gesturecast.stream.tools.monitor.plot import (
    AXIS_COLORS,
    GRID,
    INK,
    JOINT_GAP,
    PLOT_LEFT,
    PLOT_RIGHT,
    PLOT_WIDTH,
    STRIP_HEIGHT,
    TITLE_ROOM,
)
from helpers.png import read_png

RED = AXIS_COLORS[0]


def _strip(joint: int, axis: int) -> tuple[int, int]:
    """Top and bottom rows of one strip's frame."""
    top = TITLE_ROOM + joint * (JOINT_GAP + 3 * STRIP_HEIGHT) + JOINT_GAP + axis * STRIP_HEIGHT
    return top, top + STRIP_HEIGHT - 4


def _rows_with(image: np.ndarray, joint: int, axis: int, column: int) -> list[int]:
    """The rows inside one strip where `column` is painted exactly in that axis's colour."""
    top, bottom = _strip(joint, axis)
    painted = (image[top + 1 : bottom, column] == AXIS_COLORS[axis]).all(axis=1)
    return [top + 1 + int(row) for row in np.flatnonzero(painted)]


def test_png_round_trips_and_refuses_other_dtypes() -> None:
    pixels = np.random.default_rng(0).integers(0, 256, size=(7, 11, 3), dtype=np.uint8)
    np.testing.assert_array_equal(read_png(encode_png(pixels)), pixels)
    with pytest.raises(ValueError):
        encode_png(pixels.astype(np.float32))


def test_plot_layout_and_curves() -> None:
    """A rising x, a flat y and a falling z for the first joint: each curve where its values put it."""
    times = np.arange(90) / 30.0
    positions = np.zeros((90, 2, 3))
    positions[:, 0, 0] = times  # rises from the strip's bottom to its top
    positions[:, 0, 1] = 1.5  # flat: the middle of the strip, two rows thick
    positions[:, 0, 2] = -times
    positions[:, 1] = np.stack([np.sin(times), np.cos(times), 0.01 * times], axis=-1)
    image = read_png(encode_png(plot_image(times, positions, ["Head", "LeftHand"], "test plot")))
    assert image.shape == (plot_height(2), PLOT_WIDTH, 3) == (28 + 2 * (18 + 3 * 56) + 28, 960, 3)
    left, right = PLOT_LEFT + 2, PLOT_WIDTH - PLOT_RIGHT - 2
    top, bottom = _strip(0, 0)
    assert _rows_with(image, 0, 0, left) == [bottom - 3, bottom - 2], "x starts at the bottom"
    assert _rows_with(image, 0, 0, right) == [top + 3, top + 4], "x ends at the top"
    top, bottom = _strip(0, 1)
    assert _rows_with(image, 0, 1, PLOT_WIDTH // 2) == [bottom - 26, bottom - 25], "y flat in the middle"
    top, bottom = _strip(0, 2)
    assert _rows_with(image, 0, 2, left) == [top + 3, top + 4], "z starts at the top"
    for joint in range(2):
        for axis in range(3):
            top, bottom = _strip(joint, axis)
            strip = image[top + 1 : bottom, PLOT_LEFT + 1 : PLOT_WIDTH - PLOT_RIGHT]
            assert (strip == AXIS_COLORS[axis]).all(axis=2).sum() > 300, (joint, axis)
            assert (image[top, PLOT_LEFT : PLOT_WIDTH - PLOT_RIGHT] == INK).all(), "the strip's frame"
            assert (image[top + 2 : top + 12, 4:56] == INK).all(axis=2).any(), "its top value label"
            assert (strip == GRID).all(axis=2).any(), "the grid at the time ticks"
    assert (image[8:18, 8:200] == INK).all(axis=2).sum() > 100, "the title"
    assert (image[-24:, PLOT_LEFT - 8 :] == INK).all(axis=2).sum() > 50, "the time axis labels"


def test_plot_of_one_frame_draws_a_dot() -> None:
    image = plot_image(np.array([2.0]), np.array([[[0.1, 0.2, 0.3]]]), ["Head"], "one frame")
    top, bottom = _strip(0, 0)
    assert image.shape == (plot_height(1), PLOT_WIDTH, 3)
    assert _rows_with(image, 0, 0, PLOT_LEFT) == [bottom - 26, bottom - 25]
    assert (image[top + 1 : bottom, PLOT_LEFT + 1 : PLOT_WIDTH - PLOT_RIGHT] == RED).all(axis=2).sum() == 0
