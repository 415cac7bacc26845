"""The canvas the evaluation plots draw on: PNG bytes read back by an independent reader, and drawn pixels where
the panel maps them."""

from __future__ import annotations

import numpy as np

from gesturecast.model.core.png import Canvas, encode_png, panel_grid
from helpers.png import read_png


def test_png_round_trip_and_plot_drawing(tmp_path):
    rng = np.random.default_rng(3)
    pixels = rng.integers(0, 256, size=(7, 11, 3), dtype=np.uint8)
    np.testing.assert_array_equal(read_png(encode_png(pixels)), pixels)
    canvas = Canvas(200, 120)
    panel = panel_grid(canvas, 1, 1, limits=[((0.0, 1.0), (0.0, 1.0))])[0]
    panel.plot(np.array([0.0, 1.0]), np.array([0.0, 1.0]), (0, 0, 255))
    panel.scatter(np.array([0.5]), np.array([0.5]), (255, 0, 0))
    panel.frame("title 1.5", "x", "y")
    canvas.save(tmp_path / "p.png")
    image = read_png((tmp_path / "p.png").read_bytes())
    assert image.shape == (120, 200, 3)
    cx, cy = (int(round(v)) for v in panel.to_pixels(np.array(0.5), np.array(0.5)))
    assert tuple(image[cy, cx]) == (255, 0, 0)
    assert (image == (0, 0, 255)).all(axis=-1).sum() > 50
    assert (image == 0).all(axis=-1).sum() > 100  # frame and text
