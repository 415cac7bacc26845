"""The monitor's `--plot`: selected joints' world positions over stream time, three strips per joint (x, y, z),
drawn on the project's raster (gesturecast.model.core.png), so no plotting library is needed."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from gesturecast.model.core.png import Canvas, Colour, nice_step, text_width

PLOT_WIDTH = 960
PLOT_LEFT = 64  # room for value labels
PLOT_RIGHT = 16
STRIP_HEIGHT = 56
JOINT_GAP = 18  # the joint name's row above its three strips
TITLE_ROOM = 28  # above the first joint
AXIS_ROOM = 28  # below the last joint: the time axis and its labels
TEXT_SCALE = 2  # font pixels per glyph pixel
INK: Colour = (40, 40, 40)
GRID: Colour = (225, 225, 225)
AXIS_COLORS: tuple[Colour, Colour, Colour] = ((200, 40, 40), (30, 140, 30), (40, 80, 210))  # x, y, z


def plot_height(joints: int) -> int:
    """Height in pixels of the plot of `joints` joints."""
    return TITLE_ROOM + joints * (JOINT_GAP + 3 * STRIP_HEIGHT) + AXIS_ROOM


def _outline(canvas: Canvas, top: int, left: int, bottom: int, right: int, colour: Colour) -> None:
    """A one-pixel rectangle outline (inclusive corners)."""
    for x0, y0, x1, y1 in (
        (left, top, right, top),
        (left, bottom, right, bottom),
        (left, top, left, bottom),
        (right, top, right, bottom),
    ):
        canvas.line(x0, y0, x1, y1, colour)


def plot_image(times: np.ndarray, positions: np.ndarray, names: Sequence[str], title: str) -> np.ndarray:
    """An RGB image (H, W, 3) uint8 of positions (N, K, 3) at `times` (N,): per joint three strips (x red,
    y green, z blue), each scaled to its own range (printed at its left), sharing one time axis in seconds."""
    times = np.asarray(times, dtype=float)
    if len(times) == 1:  # one frame: a dot, drawn as a segment of no length
        times, positions = np.repeat(times, 2), np.repeat(positions, 2, axis=0)
    t0, t1 = float(times.min()), float(times.max())
    t_span = t1 - t0 if t1 > t0 else 1.0
    block = JOINT_GAP + 3 * STRIP_HEIGHT
    canvas = Canvas(PLOT_WIDTH, plot_height(len(names)))
    right = PLOT_WIDTH - PLOT_RIGHT
    canvas.text(8, 8, title, INK, TEXT_SCALE)
    step = nice_step(t_span)
    ticks = np.arange(math.ceil(t0 / step) * step, t1 + step * 1e-6, step)
    tick_x = np.rint(PLOT_LEFT + (ticks - t0) / t_span * (right - PLOT_LEFT)).astype(int)
    x = PLOT_LEFT + (times - t0) / t_span * (right - PLOT_LEFT)
    for joint, name in enumerate(names):
        y0 = TITLE_ROOM + joint * block
        canvas.text(PLOT_LEFT, y0 + 4, name, INK, TEXT_SCALE)
        for axis in range(3):
            s0 = y0 + JOINT_GAP + axis * STRIP_HEIGHT
            s1 = s0 + STRIP_HEIGHT - 4
            values = positions[:, joint, axis]
            low, high = float(values.min()), float(values.max())
            middle, half = (low + high) / 2, max(high - low, 1e-3) / 2
            for grid_x in tick_x.clip(PLOT_LEFT, right):
                canvas.line(grid_x, s0 + 1, grid_x, s1 - 1, GRID)
            _outline(canvas, s0, PLOT_LEFT, s1, right, INK)
            y = s1 - 3 - (values - (middle - half)) / (2 * half) * (s1 - s0 - 6)
            canvas.polyline(x, y, AXIS_COLORS[axis], thickness=2)
            decimals = max(3, 1 - math.floor(math.log10(2 * half)))
            canvas.text(4, s0 + 2, f"{middle + half:.{decimals}f}", INK, TEXT_SCALE)
            canvas.text(4, s1 - 11, f"{middle - half:.{decimals}f}", INK, TEXT_SCALE)
            canvas.text(PLOT_LEFT - 12, (s0 + s1) // 2 - 5, "xyz"[axis], AXIS_COLORS[axis], TEXT_SCALE)
    axis_y = TITLE_ROOM + len(names) * block + 4
    for tick, position in zip(ticks, tick_x):
        canvas.line(position, axis_y - 4, position, axis_y - 1, INK)
        label = f"{tick:.6g}"
        canvas.text(position - text_width(label, TEXT_SCALE) // 2, axis_y + 2, label, INK, TEXT_SCALE)
    canvas.text(right - 6, axis_y + 13, "s", INK, TEXT_SCALE)
    return canvas.pixels
