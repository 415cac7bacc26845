"""The project's one raster: a dependency-free RGB canvas with lines, markers and a 3×5 pixel font, panels that
map data coordinates to pixels, axis ticks, and PNG encoding (zlib + struct); the evaluation and monitor plot here."""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gesturecast.model.core.atomic import atomic_write

Colour = tuple[int, int, int]
BLACK: Colour = (0, 0, 0)
GREY: Colour = (200, 200, 200)
WHITE: Colour = (255, 255, 255)
#: Distinct colours for series, in order (blue, orange, green, red, purple, brown).
PALETTE: tuple[Colour, ...] = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
)

#: 3×5 glyphs, five rows top to bottom, '#' = ink. Lower case is drawn as upper case; unknown characters as '?'.
_GLYPHS = {
    "0": "### #.# #.# #.# ###",
    "1": ".#. ##. .#. .#. ###",
    "2": "### ..# ### #.. ###",
    "3": "### ..# ### ..# ###",
    "4": "#.# #.# ### ..# ..#",
    "5": "### #.. ### ..# ###",
    "6": "### #.. ### #.# ###",
    "7": "### ..# ..# .#. .#.",
    "8": "### #.# ### #.# ###",
    "9": "### #.# ### ..# ###",
    "A": ".#. #.# ### #.# #.#",
    "B": "##. #.# ##. #.# ##.",
    "C": ".## #.. #.. #.. .##",
    "D": "##. #.# #.# #.# ##.",
    "E": "### #.. ##. #.. ###",
    "F": "### #.. ##. #.. #..",
    "G": ".## #.. #.# #.# .##",
    "H": "#.# #.# ### #.# #.#",
    "I": "### .#. .#. .#. ###",
    "J": "..# ..# ..# #.# .#.",
    "K": "#.# #.# ##. #.# #.#",
    "L": "#.. #.. #.. #.. ###",
    "M": "#.# ### ### #.# #.#",
    "N": "##. #.# #.# #.# #.#",
    "O": ".#. #.# #.# #.# .#.",
    "P": "##. #.# ##. #.. #..",
    "Q": ".#. #.# #.# ##. .##",
    "R": "##. #.# ##. #.# #.#",
    "S": ".## #.. .#. ..# ##.",
    "T": "### .#. .#. .#. .#.",
    "U": "#.# #.# #.# #.# ###",
    "V": "#.# #.# #.# #.# .#.",
    "W": "#.# #.# ### ### #.#",
    "X": "#.# #.# .#. #.# #.#",
    "Y": "#.# #.# .#. .#. .#.",
    "Z": "### ..# .#. #.. ###",
    ".": "... ... ... ... .#.",
    ",": "... ... ... .#. #..",
    "-": "... ... ### ... ...",
    "+": "... .#. ### .#. ...",
    ":": "... .#. ... .#. ...",
    "=": "... ### ... ### ...",
    "(": ".#. #.. #.. #.. .#.",
    ")": ".#. ..# ..# ..# .#.",
    "/": "..# ..# .#. #.. #..",
    "%": "#.# ..# .#. #.. #.#",
    "_": "... ... ... ... ###",
    "<": "..# .#. #.. .#. ..#",
    ">": "#.. .#. ..# .#. #..",
    "'": ".#. .#. ... ... ...",
    " ": "... ... ... ... ...",
    "?": "### ..# .## ... .#.",
}
GLYPH_W, GLYPH_H = 3, 5


def _glyph(char: str) -> np.ndarray:
    """The (5, 3) boolean bitmap of one character."""
    rows = _GLYPHS.get(char.upper(), _GLYPHS["?"]).split()
    return np.array([[c == "#" for c in row] for row in rows], dtype=bool)


def text_width(text: str, scale: int = 1) -> int:
    """Width in pixels of `text` drawn at `scale` (one blank column between glyphs)."""
    return max(0, len(text) * (GLYPH_W + 1) - 1) * scale


def encode_png(pixels: np.ndarray) -> bytes:
    """PNG bytes of an RGB image (H, W, 3) uint8: one IDAT, filter 0 on every row."""
    if pixels.ndim != 3 or pixels.shape[2] != 3 or pixels.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 image, got {pixels.shape} {pixels.dtype}")
    pixels = np.ascontiguousarray(pixels)
    height, width = pixels.shape[:2]
    raw = np.concatenate([np.zeros((height, 1), np.uint8), pixels.reshape(height, width * 3)], axis=1).tobytes()

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")


class Canvas:
    """An RGB image on a white background; coordinates are pixels, x to the right, y downwards."""

    def __init__(self, width: int, height: int) -> None:
        self.pixels = np.full((height, width, 3), 255, dtype=np.uint8)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return self.pixels.shape[1], self.pixels.shape[0]

    def _put(self, x: np.ndarray, y: np.ndarray, colour: Colour) -> None:
        """Set the pixels at integer coordinates that fall inside the image."""
        x, y = np.round(x).astype(int), np.round(y).astype(int)
        width, height = self.size
        keep = (x >= 0) & (x < width) & (y >= 0) & (y < height)
        self.pixels[y[keep], x[keep]] = colour

    def line(self, x0: float, y0: float, x1: float, y1: float, colour: Colour = BLACK) -> None:
        """A one-pixel straight line between two points."""
        steps = int(max(abs(x1 - x0), abs(y1 - y0))) + 1
        t = np.linspace(0.0, 1.0, steps + 1)
        self._put(x0 + t * (x1 - x0), y0 + t * (y1 - y0), colour)

    def polyline(self, x: np.ndarray, y: np.ndarray, colour: Colour = BLACK, thickness: int = 1) -> None:
        """Connected line segments through the points (x[i], y[i]), each drawn as `line` draws it, in one pass
        over all points; `thickness` > 1 repeats the line on the rows below."""
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        if len(x) < 2:
            return
        dx, dy = np.diff(x), np.diff(y)
        steps = np.maximum(np.abs(dx), np.abs(dy)).astype(int) + 1
        ends = np.cumsum(steps + 1)
        segment = np.repeat(np.arange(len(dx)), steps + 1)
        t = (np.arange(ends[-1]) - np.repeat(ends - steps - 1, steps + 1)) * (1.0 / steps)[segment]
        t[ends - 1] = 1.0
        px, py = x[:-1][segment] + t * dx[segment], y[:-1][segment] + t * dy[segment]
        for row in range(thickness):
            self._put(px, py + row, colour)

    def markers(self, x: np.ndarray, y: np.ndarray, colour: Colour, radius: int = 2, hollow: bool = False) -> None:
        """A filled (or hollow) square of side 2·radius+1 centred on every point."""
        offsets = np.arange(-radius, radius + 1)
        dx, dy = np.meshgrid(offsets, offsets)
        if hollow:
            ring = (np.abs(dx) == radius) | (np.abs(dy) == radius)
            dx, dy = dx[ring], dy[ring]
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        self._put(x[:, None] + dx.ravel()[None], y[:, None] + dy.ravel()[None], colour)

    def fill(self, x0: int, y0: int, x1: int, y1: int, colour: Colour) -> None:
        """Fill the rectangle [x0, x1) × [y0, y1) (clipped to the image)."""
        width, height = self.size
        self.pixels[max(0, y0) : min(height, y1), max(0, x0) : min(width, x1)] = colour

    def text(self, x: int, y: int, text: str, colour: Colour = BLACK, scale: int = 1) -> None:
        """Draw `text` with its top-left corner at (x, y) in the 3×5 font, each font pixel scale×scale."""
        for i, char in enumerate(text):
            ys, xs = np.nonzero(np.kron(_glyph(char), np.ones((scale, scale), dtype=bool)))
            self._put(x + i * (GLYPH_W + 1) * scale + xs, y + ys, colour)

    def save(self, path: str | Path) -> None:
        """Write the image as a PNG file (atomically)."""
        with atomic_write(Path(path), "wb") as stream:
            stream.write(encode_png(self.pixels))


def nice_limits(values: np.ndarray, pad: float = 0.05) -> tuple[float, float]:
    """Axis limits covering the finite values with a margin (a unit range around a constant)."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return 0.0, 1.0
    lo, hi = float(values.min()), float(values.max())
    if hi - lo < 1e-12:
        return lo - 0.5, hi + 0.5
    margin = (hi - lo) * pad
    return lo - margin, hi + margin


def nice_step(span: float, most: int = 10) -> float:
    """The smallest of 1, 2, 5 × 10^k giving at most `most` ticks over `span`."""
    if not span > 0:
        return 1.0
    raw = span / most
    power = 10.0 ** math.floor(math.log10(raw))
    return next(m * power for m in (1, 2, 5, 10) if m * power >= raw)


def _tick_label(value: float) -> str:
    """A short tick label: up to 3 significant digits."""
    return f"{value:.3g}"


@dataclass
class Panel:
    """A plotting area of a canvas: data limits mapped onto the pixel box [left, left+width] × [top, top+height]."""

    canvas: Canvas
    left: int
    top: int
    width: int
    height: int
    xlim: tuple[float, float]
    ylim: tuple[float, float]

    def to_pixels(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Data coordinates -> pixel coordinates (y up in data is up on screen)."""
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        px = self.left + (x - self.xlim[0]) / (self.xlim[1] - self.xlim[0]) * self.width
        py = self.top + self.height - (y - self.ylim[0]) / (self.ylim[1] - self.ylim[0]) * self.height
        return px, py

    def frame(self, title: str = "", xlabel: str = "", ylabel: str = "") -> None:
        """Box, min/max tick labels on both axes, a title above and axis labels outside."""
        c, left, t, w, h = self.canvas, self.left, self.top, self.width, self.height
        for x0, y0, x1, y1 in (
            (left, t, left + w, t),
            (left, t + h, left + w, t + h),
            (left, t, left, t + h),
            (left + w, t, left + w, t + h),
        ):
            c.line(x0, y0, x1, y1, BLACK)
        c.text(left, t - 9, title)
        c.text(left, t + h + 4, _tick_label(self.xlim[0]))
        right = _tick_label(self.xlim[1])
        c.text(left + w - text_width(right), t + h + 4, right)
        c.text(left + w // 2 - text_width(xlabel) // 2, t + h + 11, xlabel)
        top_label, bottom_label = _tick_label(self.ylim[1]), _tick_label(self.ylim[0])
        c.text(left - 3 - text_width(top_label), t, top_label)
        c.text(left - 3 - text_width(bottom_label), t + h - GLYPH_H, bottom_label)
        c.text(left - 3 - text_width(ylabel), t + h // 2 - 2, ylabel)

    def scatter(self, x: np.ndarray, y: np.ndarray, colour: Colour, hollow: bool = False, radius: int = 2) -> None:
        """Markers at the finite points (x, y)."""
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        keep = np.isfinite(x) & np.isfinite(y)
        self.canvas.markers(*self.to_pixels(x[keep], y[keep]), colour, radius=radius, hollow=hollow)

    def plot(self, x: np.ndarray, y: np.ndarray, colour: Colour) -> None:
        """A polyline through the points (x, y)."""
        self.canvas.polyline(*self.to_pixels(x, y), colour)

    def diagonal(self, colour: Colour = GREY) -> None:
        """The line y = x across the panel (for generated-vs-truth scatters)."""
        lo, hi = max(self.xlim[0], self.ylim[0]), min(self.xlim[1], self.ylim[1])
        if hi > lo:
            self.plot(np.array([lo, hi]), np.array([lo, hi]), colour)


def panel_grid(
    canvas: Canvas,
    rows: int,
    cols: int,
    margin: tuple[int, int, int, int] = (40, 20, 14, 26),
    limits: list[tuple[tuple[float, float], tuple[float, float]]] | None = None,
) -> list[Panel]:
    """rows×cols panels filling the canvas row by row; margin = (left, top, right, bottom) pixels around each,
    limits = ((xlim, ylim) per panel), unit limits when omitted."""
    width, height = canvas.size
    cell_w, cell_h = width // cols, height // rows
    left, top, right, bottom = margin
    panels = []
    for i in range(rows * cols):
        xlim, ylim = limits[i] if limits else ((0.0, 1.0), (0.0, 1.0))
        r, c = divmod(i, cols)
        panels.append(
            Panel(canvas, c * cell_w + left, r * cell_h + top, cell_w - left - right, cell_h - top - bottom, xlim, ylim)
        )
    return panels


def legend(canvas: Canvas, x: int, y: int, entries: list[tuple[str, Colour]]) -> None:
    """Colour swatches with labels, one entry per line, starting at (x, y)."""
    for i, (label, colour) in enumerate(entries):
        canvas.fill(x, y + i * 9, x + 5, y + i * 9 + 5, colour)
        canvas.text(x + 8, y + i * 9, label, colour)
