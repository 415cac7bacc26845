"""A contact sheet of takes: stick figures in a front and a side view at evenly spaced moments, one row pair per
take, all at one scale, so the real take and generated ones can be compared by eye (`gesturecast evaluate
--plots`). Figures are drawn in each frame's body frame (model/features/humanlike.py), so turning and walking
do not move them; fingers are left out and the wrists are marked."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gesturecast.model.core.png import BLACK, GREY, PALETTE, Canvas, Colour, legend, text_width
from gesturecast.model.features.humanlike import FPS, body_track
from gesturecast.model.geometry.rotations import quat_apply
from gesturecast.model.geometry.skeleton import Motion

#: Moments shown per take, and the seconds of the take they are spread over.
FRAMES, START_S, WINDOW_S = 12, 10.0, 10.0
#: Pixels: one figure's cell, the row labels' column, the space above the first row and below the last.
CELL_W, CELL_H, LABEL_W, TOP, BOTTOM, PAD = 92, 170, 100, 52, 40, 10
#: Colours by role: left arm, right arm, left leg, right leg, torso and head.
LEFT_ARM, RIGHT_ARM = PALETTE[0], PALETTE[3]
LEFT_LEG, RIGHT_LEG = (150, 185, 225), (235, 160, 150)
TORSO = BLACK
HIPS_LINE: Colour = (225, 225, 225)


@dataclass(frozen=True)
class StickFigure:
    """Points (T, P, 3) of a take in the body frame (cm, origin the hips), bones (parent, child, colour), wrists."""

    points: np.ndarray
    bones: tuple[tuple[int, int, Colour], ...]
    wrists: tuple[int, int]


def _role_colour(parents: tuple[int, ...], joint: int, limbs: dict[int, Colour]) -> Colour:
    """The colour of the limb `joint` belongs to (the first limb root among it and its ancestors), else TORSO."""
    while joint >= 0:
        if joint in limbs:
            return limbs[joint]
        joint = parents[joint]
    return TORSO


def stick_figure(motion: Motion, centimetres_per_unit: float = 1.0) -> StickFigure:
    """The take's joints (none below the wrists) and end sites in the body frame, bones coloured by role."""
    track = body_track(motion, centimetres_per_unit, skip_s=0.0)
    skeleton, roles = motion.skeleton, track.roles
    parents = skeleton.parents
    below_wrist: set[int] = set()
    for joint, parent in enumerate(parents):
        if parent in roles.wrists or parent in below_wrist:
            below_wrist.add(joint)
    kept = [j for j in range(skeleton.num_joints) if j not in below_wrist]
    index = {joint: i for i, joint in enumerate(kept)}
    limbs = {
        roles.shoulders[0]: LEFT_ARM,
        roles.shoulders[1]: RIGHT_ARM,
        roles.hip_joints[0]: LEFT_LEG,
        roles.hip_joints[1]: RIGHT_LEG,
    }
    world = [track.positions[:, kept]]
    bones = [(index[parents[j]], index[j], _role_colour(parents, j, limbs)) for j in kept if parents[j] >= 0]
    for joint, offset in skeleton.end_sites:
        if joint in index and joint not in roles.wrists:
            tip = track.positions[:, joint] + quat_apply(
                track.rotations[:, joint], np.asarray(offset) * centimetres_per_unit
            )
            bones.append((index[joint], len(kept) + len(world) - 1, _role_colour(parents, joint, limbs)))
            world.append(tip[:, None])
    relative = np.concatenate(world, axis=1) - track.positions[:, None, roles.hips]
    points = np.einsum("tij,tpj->tpi", track.body_axes, relative)
    return StickFigure(points, tuple(bones), (index[roles.wrists[0]], index[roles.wrists[1]]))


def sheet_frames(frames: int) -> np.ndarray:
    """FRAMES frame indices evenly over WINDOW_S s from START_S (the last WINDOW_S s of a shorter take)."""
    duration = frames / FPS
    window = min(WINDOW_S, duration)
    start = START_S if duration >= START_S + window else max(0.0, duration - window)
    times = start + np.arange(FRAMES) * window / FRAMES
    return np.minimum(np.round(times * FPS).astype(int), frames - 1)


def _views(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(front, side) coordinates (..., 2) in cm, up second: front faces the viewer, side is seen from its right."""
    return points[..., [0, 1]], points[..., [2, 1]]


def _draw_figure(
    canvas: Canvas, figure: StickFigure, view: np.ndarray, origin: tuple[float, float], scale: float, side: bool
) -> None:
    """One figure, hips at pixel `origin`, `scale` px per cm; in the side view the nearer right limbs go on top."""
    x = origin[0] + view[:, 0] * scale
    y = origin[1] - view[:, 1] * scale
    bones = sorted(figure.bones, key=lambda bone: side and bone[2] in (RIGHT_ARM, RIGHT_LEG))
    for parent, child, colour in bones:
        canvas.polyline(np.array([x[parent], x[child]]), np.array([y[parent], y[child]]), colour, thickness=2)
    for wrist, colour in zip(figure.wrists, (LEFT_ARM, RIGHT_ARM)):
        canvas.markers(x[wrist : wrist + 1], y[wrist : wrist + 1], colour, radius=3)


def draw_contact_sheet(
    motions: dict[str, Motion], centimetres: dict[str, float], path: str | Path, title: str = ""
) -> None:
    """Write the contact sheet PNG: for each take (in order) a front row and a side row of FRAMES figures."""
    figures = {name: stick_figure(m, centimetres.get(name, 1.0)) for name, m in motions.items()}
    frames = sheet_frames(min(f.points.shape[0] for f in figures.values()))
    shown = {name: f.points[frames] for name, f in figures.items()}
    every = np.concatenate([p.reshape(-1, 3) for p in shown.values()])
    across = max(np.abs(every[:, [0, 2]]).max(), 1.0)
    low, high = float(every[:, 1].min()), float(every[:, 1].max())
    scale = min((CELL_H - 2 * PAD - 8) / max(high - low, 1.0), (CELL_W - 2 * PAD) / (2 * across))
    canvas = Canvas(LABEL_W + FRAMES * CELL_W, TOP + 2 * CELL_H * len(figures) + BOTTOM)
    heading = f"contact sheet{': ' + title if title else ''} - body frame, one scale for all"
    canvas.text(8, 8, heading, scale=2)
    for i, frame in enumerate(frames):
        label = f"{frame / FPS:.1f} S"
        canvas.text(LABEL_W + i * CELL_W + (CELL_W - text_width(label)) // 2, TOP - 12, label)
    for row, (name, figure) in enumerate(figures.items()):
        for v, view_name in enumerate(("front", "side")):
            top = TOP + (2 * row + v) * CELL_H
            canvas.fill(0, top, canvas.size[0], top + 1, GREY if v == 0 else HIPS_LINE)
            canvas.text(8, top + CELL_H // 2 - 10, name, scale=2)
            canvas.text(8, top + CELL_H // 2 + 6, view_name + (" (facing you)" if v == 0 else " (facing right)"))
            hips_y = top + PAD + 8 + high * scale
            canvas.fill(LABEL_W, int(hips_y), canvas.size[0], int(hips_y) + 1, HIPS_LINE)
            for i in range(FRAMES):
                origin = (LABEL_W + i * CELL_W + CELL_W / 2, hips_y)
                _draw_figure(canvas, figure, _views(shown[name][i])[v], origin, scale, v == 1)
    bar = 50.0 * scale
    base = canvas.size[1] - 12
    canvas.fill(8, int(base - bar), 10, base, BLACK)
    canvas.text(14, int(base - bar), "50 CM")
    legend(
        canvas,
        LABEL_W,
        canvas.size[1] - BOTTOM + 8,
        [
            ("left arm and wrist (the character's left)", LEFT_ARM),
            ("right arm and wrist", RIGHT_ARM),
            ("torso and head, legs lighter, grey line: hip height", TORSO),
        ],
    )
    canvas.save(path)
