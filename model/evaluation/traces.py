"""Traces of takes over time: both wrists' height above the hips and the hands' speed, pauses shaded, one pair of
panels per take on shared axes (`gesturecast evaluate --plots`), to see whether hands rise with speech and
drop in pauses."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gesturecast.model.core.png import BLACK, PALETTE, Canvas, Colour, Panel, legend, nice_limits, text_width
from gesturecast.model.features.humanlike import FPS, body_track, wrist_speed
from gesturecast.model.geometry.skeleton import Motion

#: Seconds shown: from the end of the skipped start, this long.
SECONDS = 30.0
#: Pixels: canvas width, one panel's height and its margins, the header.
WIDTH, PANEL_H, LEFT, RIGHT, GAP, HEADER = 1100, 80, 56, 16, 34, 44
PAUSE: Colour = (228, 228, 228)
HIPS_LEVEL: Colour = (170, 170, 170)
LEFT_WRIST, RIGHT_WRIST = PALETTE[0], PALETTE[3]
TICK_S = 5.0


def take_traces(motion: Motion, centimetres_per_unit: float = 1.0) -> dict[str, np.ndarray]:
    """Time (s), left and right wrist height above the hips (cm) and hand speed (cm/s) after the skipped start."""
    track = body_track(motion, centimetres_per_unit)
    hips = track.positions[:, track.roles.hips, 1]
    left, right = (track.positions[:, w, 1] - hips for w in track.roles.wrists)
    times = track.start + np.arange(len(hips)) / FPS
    return {"time": times, "left": left, "right": right, "speed": wrist_speed(track)}


def _shade_pauses(panel: Panel, pauses: list[tuple[float, float]]) -> None:
    """Grey bands over the pauses that fall inside the panel's time range."""
    for start, end in pauses:
        a, b = max(start, panel.xlim[0]), min(end, panel.xlim[1])
        if b > a:
            x0, x1 = panel.to_pixels(np.array([a, b]), np.zeros(2))[0]
            panel.canvas.fill(int(x0), panel.top + 1, int(np.ceil(x1)), panel.top + panel.height, PAUSE)


def _time_ticks(panel: Panel) -> None:
    """Tick marks and labels every TICK_S seconds below the panel."""
    first = np.ceil(panel.xlim[0] / TICK_S) * TICK_S
    for t in np.arange(first, panel.xlim[1] + 1e-9, TICK_S):
        x = int(round(panel.to_pixels(np.array([t]), np.zeros(1))[0][0]))
        bottom = panel.top + panel.height
        panel.canvas.fill(x, bottom, x + 1, bottom + 3, BLACK)
        label = f"{t:g}"
        if panel.left + 14 < x < panel.left + panel.width - 14:
            panel.canvas.text(x - text_width(label) // 2, bottom + 4, label)


def draw_traces(
    motions: dict[str, Motion],
    centimetres: dict[str, float],
    pauses: list[tuple[float, float]],
    path: str | Path,
    title: str = "",
) -> None:
    """Write the traces PNG: per take (in order) a wrist-height panel and a hand-speed panel over SECONDS."""
    traces = {name: take_traces(m, centimetres.get(name, 1.0)) for name, m in motions.items()}
    start = min(float(t["time"][0]) for t in traces.values())
    end = min(start + SECONDS, min(float(t["time"][-1]) for t in traces.values()))
    shown = {name: t["time"] <= end for name, t in traces.items()}
    heights = np.concatenate([np.concatenate([t["left"][shown[n]], t["right"][shown[n]]]) for n, t in traces.items()])
    speeds = np.concatenate([t["speed"][shown[n]] for n, t in traces.items()])
    height_lim = nice_limits(heights)
    speed_lim = (0.0, float(np.percentile(speeds, 99.5)) * 1.1 or 1.0)
    canvas = Canvas(WIDTH, HEADER + 2 * len(traces) * (PANEL_H + GAP) + 8)
    canvas.text(8, 8, f"traces{': ' + title if title else ''} - {start:.0f}-{end:.0f} s", scale=2)
    legend(
        canvas,
        LEFT,
        24,
        [("left wrist height", LEFT_WRIST), ("right wrist height", RIGHT_WRIST)],
    )
    legend(canvas, LEFT + 200, 24, [("hand speed, mean of both wrists (body frame)", BLACK)])
    canvas.fill(LEFT + 200, 33, LEFT + 205, 38, PAUSE)
    canvas.text(LEFT + 208, 33, "pauses shaded, grey line: hip height")
    for row, (name, t) in enumerate(traces.items()):
        keep = shown[name]
        for k, (ylim, what) in enumerate(
            ((height_lim, "wrist height above hips (cm)"), (speed_lim, "hand speed (cm/s)"))
        ):
            top = HEADER + (2 * row + k) * (PANEL_H + GAP) + 12
            panel = Panel(canvas, LEFT, top, WIDTH - LEFT - RIGHT, PANEL_H, (start, end), ylim)
            _shade_pauses(panel, pauses)
            if k == 0:
                panel.plot(np.array([start, end]), np.zeros(2), HIPS_LEVEL)
                panel.plot(t["time"][keep], t["left"][keep], LEFT_WRIST)
                panel.plot(t["time"][keep], t["right"][keep], RIGHT_WRIST)
            else:
                panel.plot(t["time"][keep], np.minimum(t["speed"][keep], ylim[1]), BLACK)
            panel.frame(f"{name}: {what}", "", "")
            _time_ticks(panel)
    canvas.text(WIDTH - RIGHT - text_width("time (s)"), canvas.size[1] - 8, "time (s)")
    canvas.save(path)
