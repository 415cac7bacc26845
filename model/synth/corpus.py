"""`gesturecast synth`: write a procedural co-speech corpus (BVH + WAV + word timings + ground-truth manifest).

Output is the `folder` layout that `gesturecast prepare --format folder` reads: NAME.bvh, NAME.wav, NAME.json,
styles.json, synth_manifest.json (style vectors, voices, phrases, pauses, gesture events and human-likeness
statistics per take) and statistics.json (those statistics averaged per style label).
Each take has its own seed derived from the corpus seed and is made from a fresh espeak-ng state, so the
output is byte-identical for the same arguments, whatever the number of workers. Everything is written to a
temporary folder renamed at the end.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import pickle
import shutil
import tempfile
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import soundfile as sf

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.core.progress import Progress
from gesturecast.model.features.audio_io import MODEL_SR
from gesturecast.model.geometry.bvh import write_bvh
from gesturecast.model.geometry.skeleton import Motion
from gesturecast.model.synth.motion import FPS, detect_prominences, synthesize_motion
from gesturecast.model.synth.speech import espeak_engine, sample_voice, synthesize_speech
from gesturecast.model.synth.statistics import STATISTICS_FILE, statistics_by_label, take_statistics
from gesturecast.model.synth.style import AXES, PRESETS, RANDOM_LABEL, Style, sample_style

MANIFEST = "synth_manifest.json"
STYLES = "styles.json"
FORMAT = "gesturecast-synth"
VERSION = 1
#: Style labels drawn in turn, take by take (the presets, then uniformly random styles).
DEFAULT_LABELS = tuple(PRESETS) + (RANDOM_LABEL,)
#: Share of pauses that are 2-5 s listening silences: a live microphone is often silent, and a model must learn to
#: rest then (with none, the longest pause is 1.6 s, and the corpus's hands move as fast in pauses as in speech).
DEFAULT_LISTENING = 0.15
#: The label of takes whose style vector was given explicitly (`synthesize_corpus(styles=...)`).
CUSTOM_LABEL = "custom"


@dataclass
class Summary:
    """What `synthesize_corpus` wrote."""

    out_dir: Path
    takes: int
    seconds: float
    words: int
    gestures: int
    styles: dict[str, int] = field(default_factory=dict)
    elapsed: float = 0.0
    statistics: dict[str, dict[str, float]] = field(default_factory=dict)


@dataclass(frozen=True)
class _TakeJob:
    """Everything one worker needs to make one take."""

    name: str
    index: int
    seed: int
    label: str
    seconds: float
    folder: str
    library: str | None
    style: tuple[float, ...] | None = None
    listening: float = DEFAULT_LISTENING


def _round(value: float) -> float:
    """Times and parameters in the JSON files, rounded to 0.1 ms."""
    return round(float(value), 4)


def make_take(job: _TakeJob) -> dict[str, Any]:
    """Synthesise and write one take (BVH, WAV, word JSON); returns its manifest entry."""
    rng = np.random.default_rng(job.seed)
    voice = sample_voice(rng)
    style = Style.from_vector(np.array(job.style)) if job.style is not None else sample_style(rng, job.label)
    speech = synthesize_speech(
        rng, job.seconds * rng.uniform(0.85, 1.15), voice, listening_fraction=job.listening, library=job.library
    )
    phrases = [(a, b) for a, b, _ in speech.phrases]
    motion, events, prominences = synthesize_motion(speech.audio, speech.sample_rate, phrases, style, rng)
    folder = Path(job.folder)
    write_bvh(folder / f"{job.name}.bvh", motion, precision=4)
    sf.write(folder / f"{job.name}.wav", speech.audio, speech.sample_rate, subtype="PCM_16")
    words = [{"start": _round(w.start), "end": _round(w.end), "word": w.word} for w in speech.words]
    (folder / f"{job.name}.json").write_text(json.dumps({"words": words}, indent=1) + "\n", encoding="utf-8")
    return {
        "style_label": job.label,
        "style": {a: _round(v) for a, v in style.as_dict().items()},
        "voice": voice.voice,
        "rate": voice.rate,
        "pitch": voice.pitch,
        "pitch_range": voice.pitch_range,
        "seed": job.seed,
        "duration": _round(speech.duration),
        "frames": motion.num_frames,
        "phrases": [{"start": _round(a), "end": _round(b), "text": text} for a, b, text in speech.phrases],
        "pauses": [{"start": _round(a), "end": _round(b)} for a, b in speech.pauses],
        "prominences": [[_round(t), _round(s)] for t, s in prominences],
        "events": [e.as_dict() for e in events],
        "words": len(words),
        "statistics": _statistics(motion, speech.audio, speech.sample_rate),
    }


def _statistics(motion: Motion, audio: np.ndarray, sr: int) -> dict[str, float] | None:
    """The take's human-likeness statistics, rounded; None for a take too short to measure."""
    try:
        return {k: _round(v) for k, v in take_statistics(motion, audio, sr).items()}
    except GesturecastError:
        return None


def _shared_styles(count: int, seed: int, labels: Sequence[str], takes_per_style: int) -> list[tuple[str, Style]]:
    """(label, style) of each take when every sampled style is used by `takes_per_style` consecutive takes: style g
    has label labels[g % len(labels)] and is drawn from its own generator (not the takes' seeds)."""
    groups = math.ceil(count / takes_per_style)
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence([seed, takes_per_style]).spawn(groups)]
    shared = [(labels[g % len(labels)], sample_style(rngs[g], labels[g % len(labels)])) for g in range(groups)]
    return [shared[i // takes_per_style] for i in range(count)]


def _jobs(
    count: int,
    seed: int,
    take_seconds: float,
    labels: Sequence[str],
    folder: Path,
    library: str | None,
    styles: Sequence[Style] | None = None,
    listening: float = DEFAULT_LISTENING,
    takes_per_style: int = 1,
) -> list[_TakeJob]:
    """One job per take: names synth_0000…, seeds spawned from the corpus seed, labels (or explicit styles) in turn;
    with `takes_per_style` > 1 consecutive takes share one sampled style (a take's own seed then varies only its
    speech and gestures)."""
    seeds = [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(count)]
    if styles:
        return [
            _TakeJob(
                f"synth_{i:04d}",
                i,
                seeds[i],
                CUSTOM_LABEL,
                take_seconds,
                str(folder),
                library,
                tuple(float(v) for v in styles[i % len(styles)].vector()),
                listening,
            )
            for i in range(count)
        ]
    if takes_per_style > 1:
        return [
            _TakeJob(
                f"synth_{i:04d}",
                i,
                seeds[i],
                label,
                take_seconds,
                str(folder),
                library,
                tuple(float(v) for v in style.vector()),
                listening,
            )
            for i, (label, style) in enumerate(_shared_styles(count, seed, labels, takes_per_style))
        ]
    return [
        _TakeJob(
            f"synth_{i:04d}",
            i,
            seeds[i],
            labels[i % len(labels)],
            take_seconds,
            str(folder),
            library,
            listening=listening,
        )
        for i in range(count)
    ]


def _check_labels(labels: Sequence[str]) -> None:
    """Reject an empty or unknown list of style labels."""
    known = set(PRESETS) | {RANDOM_LABEL}
    unknown = [label for label in labels if label not in known]
    if not labels or unknown:
        raise GesturecastError(f"style labels must be among {', '.join(sorted(known))}; got {list(labels)}")


def _prepare_target(out_dir: Path, overwrite: bool) -> None:
    """Refuse to replace a non-empty folder unless `overwrite`; the parent must exist (it is created)."""
    if out_dir.exists() and not out_dir.is_dir():
        raise GesturecastError(f"{out_dir}: exists and is not a folder")
    if out_dir.is_dir() and any(out_dir.iterdir()) and not overwrite:
        raise GesturecastError(f"{out_dir}: folder is not empty (use --force to replace it)")
    out_dir.parent.mkdir(parents=True, exist_ok=True)


def _warm_up(library: str | None) -> None:
    """Pool initialiser: load espeak-ng and run the lazily compiled audio paths once, synthesising nothing."""
    espeak_engine(library)
    detect_prominences(np.random.default_rng(0).normal(0.0, 0.1, MODEL_SR).astype(np.float32), MODEL_SR)


def _take_in_child(job: _TakeJob) -> dict[str, Any]:
    """make_take in a child forked from this warmed-up worker, whose espeak-ng has never synthesised.

    espeak-ng carries synthesis state from one utterance to the next, so a take is byte-reproducible only
    from a fresh engine; forking gives every take the same fresh one without paying start-up again.
    """
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(read_end)
        try:
            payload = pickle.dumps(("ok", make_take(job)))
        except BaseException as exc:  # reported to the parent, which raises it
            expected = isinstance(exc, GesturecastError)
            payload = pickle.dumps(("error", str(exc) if expected else traceback.format_exc()))
        with os.fdopen(write_end, "wb") as stream:
            stream.write(payload)
        os._exit(0)
    os.close(write_end)
    with os.fdopen(read_end, "rb") as stream:
        data = stream.read()
    os.waitpid(pid, 0)
    if not data:
        raise GesturecastError(f"synth: the process making take {job.name} died")
    status, value = pickle.loads(data)
    if status == "error":
        raise GesturecastError(f"synth: take {job.name}: {value}")
    return value


def _run(jobs: list[_TakeJob], workers: int, library: str | None, progress: Progress | None) -> list[dict[str, Any]]:
    """Make every take in `workers` warmed-up worker processes, one forked child per take; job order kept."""
    context = multiprocessing.get_context("spawn")
    results: list[dict[str, Any]] = []
    with context.Pool(processes=workers, initializer=_warm_up, initargs=(library,)) as pool:
        for result in pool.imap(_take_in_child, jobs, chunksize=1):
            results.append(result)
            if progress:
                progress.update()
    return results


def _write_statistics(folder: Path, takes: dict[str, dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Write STATISTICS_FILE: the human-likeness statistics averaged per style label; returns them."""
    rows: dict[str, list[dict[str, float]]] = {}
    for entry in takes.values():
        if entry["statistics"] is not None:
            rows.setdefault(entry["style_label"], []).append(entry["statistics"])
    by_label = statistics_by_label(rows)
    (folder / STATISTICS_FILE).write_text(json.dumps({"by_style": by_label}, indent=1) + "\n")
    return by_label


def synthesize_corpus(
    out_dir: str | os.PathLike[str],
    minutes: float,
    seed: int = 0,
    *,
    take_seconds: float = 40.0,
    labels: Sequence[str] = DEFAULT_LABELS,
    workers: int | None = None,
    library: str | None = None,
    overwrite: bool = False,
    show_progress: bool = True,
    styles: Sequence[Style] | None = None,
    listening: float = DEFAULT_LISTENING,
    takes_per_style: int = 1,
) -> Summary:
    """Write about `minutes` of procedural co-speech takes of ≈take_seconds each to out_dir; see module doc.

    `styles`, when given, replaces the labels: take i gets exactly styles[i % len(styles)], labelled "custom"
    (e.g. test takes inside a style region held out of training). `listening` is the share of pauses that are
    2-5 s listening silences. `takes_per_style` > 1: each sampled style is used by that many consecutive takes
    with different speech (test splits, so that an exemplar can come from another take of exactly the same style).
    """
    started = time.perf_counter()
    out_dir = Path(out_dir)
    if not minutes > 0 or not take_seconds >= 5.0:
        raise GesturecastError(f"synth needs minutes > 0 and take length >= 5 s; got {minutes} min, {take_seconds} s")
    if not 0.0 <= listening < 1.0:
        raise GesturecastError(f"synth needs a listening share in [0, 1), got {listening}")
    if takes_per_style < 1:
        raise GesturecastError(f"synth needs takes per style >= 1, got {takes_per_style}")
    _check_labels(labels)
    _prepare_target(out_dir, overwrite)
    espeak_engine(library)
    count = max(1, math.ceil(minutes * 60.0 / take_seconds))
    workers = min(count, workers if workers is not None else min(2, os.cpu_count() or 1))
    temporary = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    temporary.chmod(0o755)
    try:
        jobs = _jobs(count, seed, take_seconds, labels, temporary, library, styles, listening, takes_per_style)
        progress = Progress(count, "synth") if show_progress else None
        entries = _run(jobs, workers, library, progress)
        takes = {job.name: entry for job, entry in zip(jobs, entries)}
        (temporary / STYLES).write_text(json.dumps({n: e["style_label"] for n, e in takes.items()}, indent=1) + "\n")
        manifest = {
            "format": FORMAT,
            "version": VERSION,
            "seed": seed,
            "fps": FPS,
            "sample_rate": MODEL_SR,
            "take_seconds": take_seconds,
            "listening": listening,
            "takes_per_style": takes_per_style,
            "axes": list(AXES),
            "takes": takes,
        }
        (temporary / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
        statistics = _write_statistics(temporary, takes)
        if progress:
            progress.close()
        if out_dir.exists():
            shutil.rmtree(out_dir)
        os.replace(temporary, out_dir)
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
    labels_count: dict[str, int] = {}
    for entry in takes.values():
        labels_count[entry["style_label"]] = labels_count.get(entry["style_label"], 0) + 1
    return Summary(
        out_dir=out_dir,
        takes=count,
        seconds=sum(e["duration"] for e in takes.values()),
        words=sum(e["words"] for e in takes.values()),
        gestures=sum(len(e["events"]) for e in takes.values()),
        styles=labels_count,
        elapsed=time.perf_counter() - started,
        statistics=statistics,
    )
