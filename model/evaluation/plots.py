"""The PNG plots of an evaluation report (`gesturecast evaluate --plots DIR`): style fidelity, the style-embedding
projection, the hand-speed profiles and closed-loop stability."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from gesturecast.model.core.png import BLACK, GREY, PALETTE, Canvas, Colour, legend, nice_limits, panel_grid
from gesturecast.model.evaluation.metrics import SPEED_EDGES
from gesturecast.model.evaluation.report import fmt
from gesturecast.model.synth.style import AXES


def _ramp(values: np.ndarray) -> list[Colour]:
    """Blue (0) to red (1) colours for values in [0, 1]."""
    v = np.clip(np.asarray(values, dtype=float), 0.0, 1.0)
    return [(int(30 + 200 * x), 60, int(230 - 200 * x)) for x in v]


def plot_style_fidelity(report: dict[str, Any], path: Path) -> None:
    """Generated vs ground-truth statistic per axis, one panel each; held-out takes hollow."""
    per_take = report["style_fidelity"]["per_take"]
    held = np.array([p["in_region"] for p in per_take])
    limits, data = [], []
    for axis in AXES:
        x = np.array([p["truth"][axis] for p in per_take])
        y = np.array([p["generated"][axis] for p in per_take])
        lim = nice_limits(np.concatenate([x, y]))
        limits.append((lim, lim))
        data.append((x, y))
    canvas = Canvas(960, 520)
    for axis, panel, (x, y) in zip(AXES, panel_grid(canvas, 2, 4, limits=limits), data):
        panel.diagonal()
        panel.scatter(x[~held], y[~held], PALETTE[0])
        panel.scatter(x[held], y[held], PALETTE[3], hollow=True, radius=3)
        r = report["style_fidelity"]["statistics"][axis]["r_all"]
        panel.frame(f"{axis} r={fmt(r)}", "truth", "gen")
    legend(canvas, 8, 504, [("outside region", PALETTE[0]), ("held-out region", PALETTE[3])])
    canvas.save(path)


def plot_style_projection(report: dict[str, Any], path: Path) -> None:
    """The exemplar embeddings' PCA plane, one panel per style axis, points coloured by that axis (blue 0, red 1)."""
    points = report["style_projection"]["points"]
    pc = np.array([p["pc"] for p in points])
    held = np.array([p["in_region"] for p in report["style_fidelity"]["per_take"]])
    lim = (nice_limits(pc[:, 0]), nice_limits(pc[:, 1]))
    canvas = Canvas(960, 520)
    for axis, panel in zip(AXES, panel_grid(canvas, 2, 4, limits=[lim] * len(AXES))):
        colours = _ramp(np.array([p["style"][axis] for p in points]))
        for i, colour in enumerate(colours):
            panel.scatter(pc[i : i + 1, 0], pc[i : i + 1, 1], colour, hollow=bool(held[i]), radius=3 if held[i] else 2)
        panel.frame(f"{axis} (blue 0 red 1)", "pc1", "pc2")
    canvas.save(path)


def plot_speed_profile(report: dict[str, Any], path: Path) -> None:
    """Hand-speed histograms of ground truth and generated motion (all takes, held-out takes)."""
    canvas = Canvas(720, 280)
    sections = [(k, report["timing"][k]) for k in ("all", "held_out") if "hand_speed_histogram" in report["timing"][k]]
    centres = (SPEED_EDGES[:-1] + SPEED_EDGES[1:]) / 2
    top = max(
        max(s["hand_speed_histogram"]["ground_truth"] + s["hand_speed_histogram"]["generated"]) for _, s in sections
    )
    panels = panel_grid(canvas, 1, 2, limits=[((0.0, float(SPEED_EDGES[-1])), (0.0, top * 1.05))] * 2)
    for panel, (name, section) in zip(panels, sections):
        panel.plot(centres, np.array(section["hand_speed_histogram"]["ground_truth"]), BLACK)
        panel.plot(centres, np.array(section["hand_speed_histogram"]["generated"]), PALETTE[1])
        panel.frame(f"{name} hellinger {fmt(section['hellinger_hand_speed'], 3)}", "hand speed cm/s", "share")
    legend(canvas, 8, 264, [("ground truth", BLACK), ("generated", PALETTE[1])])
    canvas.save(path)


def plot_stability(report: dict[str, Any], path: Path) -> None:
    """Mean hand speed per minute of each closed-loop stream, and the worst stream's histograms of the first and the
    compared minute."""
    stab = report["stability"]
    curves = np.array(stab["hand_speed_per_minute"])
    worst = int(np.argmax(stab["hellinger_per_stream"]))
    first, last = np.array(stab["first_minute_histogram"][worst]), np.array(stab["compared_minute_histogram"][worst])
    minutes = np.arange(1, curves.shape[1] + 1, dtype=float)
    canvas = Canvas(720, 280)
    left, right = panel_grid(
        canvas,
        1,
        2,
        limits=[
            ((0.0, max(minutes[-1], 1.0)), nice_limits(curves)),
            ((0.0, float(SPEED_EDGES[-1])), (0.0, max(first.max(), last.max()) * 1.05)),
        ],
    )
    for i, curve in enumerate(curves):
        left.plot(minutes, curve, PALETTE[i % len(PALETTE)])
        left.scatter(minutes, curve, PALETTE[i % len(PALETTE)], radius=1)
    left.frame("hand speed per minute", "minute", "cm/s")
    centres = (SPEED_EDGES[:-1] + SPEED_EDGES[1:]) / 2
    right.plot(centres, first, GREY)
    right.plot(centres, last, PALETTE[3])
    right.frame(f"stream {worst} hellinger {fmt(stab['hellinger_first_same_audio'], 3)}", "hand speed cm/s", "share")
    legend(canvas, 8, 264, [("first minute", GREY), (f"minute {stab['compared_minute'] + 1}", PALETTE[3])])
    canvas.save(path)


PLOTS = {
    "style_fidelity.png": plot_style_fidelity,
    "style_pca.png": plot_style_projection,
    "speed_profile.png": plot_speed_profile,
    "stability.png": plot_stability,
}


def write_plots(report: dict[str, Any], folder: str | Path) -> list[Path]:
    """Write every plot of PLOTS into `folder` (created); returns the paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, plot in PLOTS.items():
        plot(report, folder / name)
        paths.append(folder / name)
    return paths
