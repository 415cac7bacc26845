"""Generated motion judged against real mocap on the same speech (`gesturecast evaluate --reference-wav`): the
model generates on a take's speech in each style asked, and the human-likeness statistics of
model/features/humanlike.py are computed for the real take and every generated one over the same span, so the
columns of the table can be read side by side."""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.core.input_files import require_regular_file
from gesturecast.model.evaluation.contact_sheet import draw_contact_sheet
from gesturecast.model.evaluation.traces import draw_traces
from gesturecast.model.features.audio_io import MODEL_SR, load_audio
from gesturecast.model.features.humanlike import (
    FPS,
    MIN_GAP,
    SKIP_S,
    STATISTICS,
    WINDOW,
    BodyRoles,
    energy_pauses,
    heading_drift,
    humanlike_statistics,
    pauses_between,
    speech_pause_ratio,
)
from gesturecast.model.features.transcripts import read_words, speech_segments_from_words
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.geometry.skeleton import Motion, resample
from gesturecast.model.geometry.units import metres_per_unit
from gesturecast.model.inference.generate import generate_files
from gesturecast.model.inference.pretrained import PretrainedModel

#: The column of the real take.
REFERENCE = "reference"
#: Rows after STATISTICS: key -> label.
EXTRA_ROWS = {
    "speech_pause_ratio": "speech/pause hand speed ratio",
    "heading_drift": "heading drift, last s minus first (deg)",
}
#: Decimals of each row in the table.
DIGITS = {
    "wrist_speed": 1,
    "wrist_height": 1,
    "above_mid": 0,
    "wrist_sideways_std": 1,
    "beyond_shoulder_p95": 1,
    "lr_height_corr": 2,
    "head_speed": 0,
    "trunk_lean_std": 1,
    "near_copy": 0,
    "speech_pause_ratio": 2,
    "heading_drift": 1,
}
#: The fewest frames the statistics take (after the skipped seconds they need two windows apart).
MIN_FRAMES = int(round(SKIP_S * FPS)) + WINDOW + MIN_GAP + 2


@dataclass(frozen=True)
class ReferenceOptions:
    """What to judge: speech, mocap and word timings (both optional), styles (empty: the model's), seed, plots."""

    wav: Path
    reference: Path | None = None
    words: Path | None = None
    styles: tuple[str, ...] = ()
    seed: int = 0
    plots: Path | None = None


@dataclass
class Judged:
    """A finished comparison: the report as the JSON holds it, the takes over the common span, their units, pauses."""

    report: dict[str, Any]
    motions: dict[str, Motion]
    centimetres: dict[str, float]
    pauses: list[tuple[float, float]]


def centimetres_per_unit(motion: Motion) -> float:
    """Centimetres in one length unit of the motion's skeleton."""
    return metres_per_unit(motion.skeleton.units) * 100.0


def read_pauses(wav: Path, audio: np.ndarray, words: Path | None) -> tuple[list[tuple[float, float]], str]:
    """(pauses, where they came from): the gaps between the words of `words` when given, else `energy_pauses`."""
    if words is None:
        return energy_pauses(audio, MODEL_SR), f"energy of {wav.name}"
    timed = read_words(words)
    if not timed:
        raise InputFileError(words, "no words in the word timings")
    segments = speech_segments_from_words(timed, len(audio) / MODEL_SR, max_silence=0.0, margin=0.0)
    return pauses_between(segments), f"words of {words.name}"


def column_names(styles: tuple[str, ...]) -> list[str]:
    """A column name per style: the name itself, a BVH clip's file stem (its path when stems collide)."""
    if len(set(styles)) != len(styles):
        twice = next(s for s in styles if styles.count(s) > 1)
        raise GesturecastError(f"--style {twice} is given twice")
    stems = [Path(s).stem if s.lower().endswith(".bvh") else s for s in styles]
    names = [stem if stems.count(stem) == 1 and stem != REFERENCE else style for stem, style in zip(stems, styles)]
    if REFERENCE in names:
        raise GesturecastError(f"a style may not be called {REFERENCE!r} (the column of the real take)")
    return names


def generate_takes(model: PretrainedModel, wav: Path, styles: tuple[str, ...], seed: int) -> dict[str, Motion]:
    """The model's motion on `wav` per style by column name, made as `gesturecast generate` makes it (via BVH)."""
    motions = {}
    with tempfile.TemporaryDirectory(prefix="gesturecast-reference-") as folder:
        for i, (name, style) in enumerate(zip(column_names(styles), styles)):
            (path,) = generate_files(model, wav, style, Path(folder) / f"take_{i}.bvh", seed=seed)
            motions[name] = read_bvh(path)
    return motions


def common_span(motions: dict[str, Motion], sources: dict[str, Path]) -> dict[str, Motion]:
    """Every take at 30 fps cut to the shortest one's length; InputFileError naming its file when that is too short."""
    at_fps = {name: m if m.fps == FPS else resample(m, FPS) for name, m in motions.items()}
    shortest = min(at_fps, key=lambda name: at_fps[name].num_frames)
    frames = at_fps[shortest].num_frames
    if frames < MIN_FRAMES:
        raise InputFileError(
            sources[shortest],
            f"too short to judge: {frames / FPS:.1f} s, the statistics need at least {MIN_FRAMES / FPS:.1f} s",
        )
    return {name: Motion(m.skeleton, m.rotations[:frames], m.positions[:frames], FPS) for name, m in at_fps.items()}


def take_statistics(motion: Motion, pauses: list[tuple[float, float]]) -> dict[str, float]:
    """STATISTICS of one take plus `pauses_dropped` and EXTRA_ROWS (the ratio NaN without both speech and pauses)."""
    cm = centimetres_per_unit(motion)
    stats = humanlike_statistics(motion, pauses, cm)
    counted = stats["pauses_counted"]
    stats["pauses_dropped"] = float(round(stats["pause_drops"] * counted)) if counted else 0.0
    try:
        stats["speech_pause_ratio"] = speech_pause_ratio(motion, pauses, cm)
    except GesturecastError:
        stats["speech_pause_ratio"] = float("nan")
    stats["heading_drift"] = heading_drift(motion)
    return stats


def _check_roles(motion: Motion, source: Path, what: str) -> None:
    """InputFileError naming `source` when the skeleton lacks a joint the statistics read."""
    try:
        BodyRoles.of(motion.skeleton)
    except GesturecastError as exc:
        raise InputFileError(source, f"{what}: {exc}") from None


def judge_against_reference(model: PretrainedModel, options: ReferenceOptions) -> Judged:
    """Generate on the speech per style, read the real take, compute every take's statistics over a shared span."""
    for path in (options.wav, options.reference, options.words):
        if path is not None:
            require_regular_file(path)
    audio = load_audio(options.wav)
    pauses, pause_source = read_pauses(options.wav, audio, options.words)
    styles = options.styles or tuple(model.styles)
    if not styles:
        raise GesturecastError(f"{model.path} has no named styles: give --style NAME or --style CLIP.bvh")
    motions: dict[str, Motion] = {}
    sources: dict[str, Path] = {}
    if options.reference is not None:
        motions[REFERENCE] = read_bvh(options.reference)
        sources[REFERENCE] = options.reference
        _check_roles(motions[REFERENCE], options.reference, "the reference take")
    generated = generate_takes(model, options.wav, styles, options.seed)
    for name, motion in generated.items():
        _check_roles(motion, model.path, "the model's skeleton")
        motions[name], sources[name] = motion, options.wav
    durations = {name: m.duration for name, m in motions.items()}
    motions = common_span(motions, sources)
    end = next(iter(motions.values())).duration
    report = {
        "mode": "reference",
        "model": str(model.path),
        "speech": str(options.wav),
        "reference": str(options.reference) if options.reference is not None else None,
        "words": str(options.words) if options.words is not None else None,
        "pauses_from": pause_source,
        "seed": options.seed,
        "span_s": [SKIP_S, end],
        "durations_s": durations,
        "styles": dict(zip(generated, styles)),
        "labels": {**STATISTICS, **EXTRA_ROWS},
        "pauses": [[a, b] for a, b in pauses],
        "takes": {name: take_statistics(m, pauses) for name, m in motions.items()},
    }
    judged = Judged(report, motions, {name: centimetres_per_unit(m) for name, m in motions.items()}, pauses)
    if options.plots is not None:
        report["plots"] = [str(p) for p in write_reference_plots(judged, options.plots)]
    return judged


def write_reference_plots(judged: Judged, folder: Path) -> list[Path]:
    """The contact sheet and the traces PNG of a comparison, written into `folder` (created); returns the paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    title = f"{Path(judged.report['speech']).stem}, model {Path(judged.report['model']).stem}"
    paths = [folder / "contact_sheet.png", folder / "traces.png"]
    draw_contact_sheet(judged.motions, judged.centimetres, paths[0], title)
    draw_traces(judged.motions, judged.centimetres, judged.pauses, paths[1], title)
    return paths


def cell(stats: dict[str, float], key: str) -> str:
    """One table cell: the value with the row's decimals (no "-0.0"), pause drops as "k of n", '-' for NaN."""
    if key == "pause_drops":
        counted = int(stats["pauses_counted"])
        return f"{int(stats['pauses_dropped'])} of {counted}" if counted else "-"
    value = stats[key]
    if value is None or math.isnan(value):
        return "-"
    text = f"{value:.{DIGITS[key]}f}"
    return text[1:] if text.startswith("-") and not text.strip("-0.") else text


def format_reference_table(report: dict[str, Any]) -> str:
    """The table `gesturecast evaluate --reference-wav` prints: one row per statistic, one column per take."""
    takes = report["takes"]
    start, end = report["span_s"]
    heading = f"judged on {Path(report['speech']).name}, {start:.1f}-{end:.1f} s"
    if report["reference"]:
        heading += f", against {Path(report['reference']).name}"
    lines = [
        heading + f"; pauses from the {report['pauses_from']}; model {Path(report['model']).name}",
    ]
    labels = report["labels"]
    label_width = max(len(label) for label in labels.values()) + 2
    widths = {name: max(len(name), 8) + 2 for name in takes}
    lines.append(f"{'statistic':<{label_width}}" + "".join(f"{name:>{widths[name]}}" for name in takes))
    for key, label in labels.items():
        lines.append(f"{label:<{label_width}}" + "".join(f"{cell(s, key):>{widths[n]}}" for n, s in takes.items()))
    return "\n".join(lines)
