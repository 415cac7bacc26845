"""Data preparation (`gesturecast prepare`): pairs of BVH + WAV (+ word timings) become 30 fps speech
and pose features, cut to speech segments, static segments dropped, with normalisation statistics.

Per take: motion resampled to 30 fps and stripped of fingers/End joints; audio loudness-normalised
to −20 LUFS, then turned into the same causal features live streaming computes; silences longer than
0.5 s cut using word timings, or an energy voice-activity detector when there is no transcript;
segments whose mean hand speed in root space is below 10 cm/s dropped. Optional mirroring doubles
the data. Everything is written to a temporary folder that is renamed into place at the end. A take that
cannot be used is skipped with a one-line reason on stderr; the others are prepared."""

from __future__ import annotations

import math
import os
import re
import shutil
import signal
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.core.interrupts import interrupt_on_signals, signals_deferred
from gesturecast.model.core.json_file import read_json
from gesturecast.model.core.progress import Progress
from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.features.loudness import normalize_loudness
from gesturecast.model.features.motion_decoding import features_to_world
from gesturecast.model.features.motion_features import FeatureLayout, Normalizer, motion_to_features
from gesturecast.model.features.speech_features import SpeechFeatureConfig, speech_features
from gesturecast.model.features.transcripts import read_words, speech_segments_from_energy, speech_segments_from_words
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.geometry.mirror import mirror_motion
from gesturecast.model.geometry.skeleton import Skeleton, drop_joints_matching, resample
from gesturecast.model.nets.config import DataConfig
from gesturecast.model.training.dataset import write_manifest
from gesturecast.model.training.losses import WorldScales

FORMATS = ("zeggs", "genea", "folder")
MAX_LENGTH_MISMATCH_S = 1.0


@dataclass(frozen=True)
class PrepareOptions:
    """What `prepare` does beyond the config's data section."""

    max_silence: float = 0.5
    min_hand_speed: float = 10.0
    hand_joints: tuple[str, ...] = ("LeftHand", "RightHand")
    mirror: bool = False
    workers: int = 2


@dataclass(frozen=True)
class TakeSource:
    """The files of one take, as found by a format's discovery rule."""

    name: str
    bvh: Path
    wav: Path
    words: Path | None
    style: str


@dataclass
class TakeResult:
    """What one worker returns for a take (or its variant, when mirrored)."""

    name: str
    style: str
    audio: np.ndarray
    motion: np.ndarray
    segments: list[tuple[int, int]]
    timing: str
    frames_total: int
    frames_silence: int
    static_dropped: int
    skeleton: dict = field(default_factory=dict)
    full_skeleton: dict = field(default_factory=dict)
    layout: dict = field(default_factory=dict)


def discover(fmt: str, src: Path) -> list[TakeSource]:
    """The takes of a dataset folder in one of FORMATS (see the README's data section)."""
    if not src.is_dir():
        raise InputFileError(src, "not a folder")
    if fmt == "zeggs":
        return _pairs(src, src, None, _zeggs_style(src))
    if fmt == "genea":
        for sub in ("bvh", "wav"):
            if not (src / sub).is_dir():
                raise InputFileError(src, f"not a GENEA 2022 layout: no {sub}/ folder")
        return _pairs(src / "bvh", src / "wav", src / "tsv", lambda name: "genea")
    if fmt == "folder":
        styles = _folder_styles(src)
        return _pairs(src, src, src, lambda name: styles.get(name, name))
    raise GesturecastError(f"unknown format {fmt!r}: use one of {', '.join(FORMATS)}")


def _pairs(bvh_dir: Path, wav_dir: Path, words_dir: Path | None, style_of) -> list[TakeSource]:
    takes = []
    for bvh in sorted(bvh_dir.glob("*.bvh")):
        wav = wav_dir / f"{bvh.stem}.wav"
        words = None
        if words_dir is not None:
            words = next(
                (p for ext in (".TextGrid", ".tsv", ".json") if (p := words_dir / f"{bvh.stem}{ext}").is_file()), None
            )
        takes.append(TakeSource(bvh.stem, bvh, wav, words, style_of(bvh.stem)))
    if not takes:
        raise InputFileError(bvh_dir, "no .bvh files found")
    return takes


def _zeggs_style(src: Path):
    """ZEGGS names takes like `067_Speech_2_x_1_0`: the style is the second field (or info.csv's)."""
    table: dict[str, str] = {}
    info = src / "info.csv"
    if info.is_file():
        lines = info.read_text().splitlines()
        header = [h.strip().lower() for h in lines[0].split(",")] if lines else []
        if "file" in header and "style" in header:
            fi, si = header.index("file"), header.index("style")
            for line in lines[1:]:
                cells = line.split(",")
                if len(cells) > max(fi, si):
                    table[Path(cells[fi].strip()).stem] = cells[si].strip()
    return lambda name: table.get(name) or (name.split("_")[1] if name.count("_") >= 1 else name)


def _folder_styles(src: Path) -> dict[str, str]:
    """Optional `styles.json` ({take: style}) of the folder layout."""
    path = src / "styles.json"
    if not path.is_file():
        return {}
    data = read_json(path)
    if not isinstance(data, dict):
        raise InputFileError(path, "expected an object mapping take names to style labels")
    return {str(k): str(v) for k, v in data.items()}


def _frame_ranges(segments: list[tuple[float, float]], fps: float, frames: int) -> list[tuple[int, int]]:
    ranges = [(max(0, int(np.ceil(a * fps))), min(frames, int(np.floor(b * fps)))) for a, b in segments]
    return [(a, b) for a, b in ranges if b > a]


def _hand_speed(
    features: np.ndarray, layout: FeatureLayout, skeleton: Skeleton, fps: float, hands: list[int]
) -> np.ndarray:
    """Per-frame mean speed of the hand joints in root space (skeleton units per second)."""
    _, world = features_to_world(features, layout, skeleton, fps, root_space=True)
    speed = np.linalg.norm(np.diff(world[:, hands], axis=0), axis=-1).mean(axis=-1) * fps
    return np.concatenate([speed[:1], speed])


def prepare_take(take: TakeSource, data: DataConfig, options: PrepareOptions) -> list[TakeResult]:
    """Features and kept segments of one take (two results when mirroring). Raises on a bad pair."""
    full = read_bvh(take.bvh)
    motion = drop_joints_matching(resample(full, data.fps), data.drop)
    if motion.num_frames < 2:
        raise InputFileError(take.bvh, f"{motion.num_frames} frame(s) at {data.fps:g} fps: a take needs at least 2")
    if not take.wav.is_file():
        raise InputFileError(take.wav, "audio file missing for this take")
    audio = normalize_loudness(load_audio(take.wav), 16000)
    audio_s, motion_s = len(audio) / 16000, motion.num_frames / data.fps
    if abs(audio_s - motion_s) > MAX_LENGTH_MISMATCH_S:
        raise InputFileError(take.wav, f"audio is {audio_s:.2f} s but the motion {take.bvh.name} is {motion_s:.2f} s")
    speech = speech_features(audio, SpeechFeatureConfig(fps=int(data.fps)))
    frames = min(len(speech), motion.num_frames)
    if take.words is not None:
        seconds, timing = speech_segments_from_words(read_words(take.words), audio_s, options.max_silence), "transcript"
    else:
        seconds, timing = speech_segments_from_energy(audio, 16000, options.max_silence), "energy VAD"
    segments = _frame_ranges(seconds, data.fps, frames)
    speech_frames = sum(b - a for a, b in segments)
    hands = [motion.skeleton.index(n) for n in options.hand_joints if n in motion.skeleton.names]
    if len(hands) != len(options.hand_joints):
        raise InputFileError(take.bvh, f"skeleton lacks the hand joints {list(options.hand_joints)}")
    min_speed = options.min_hand_speed * (0.01 if motion.skeleton.units == "m" else 1.0)
    variants = [(take.name, motion)]
    if options.mirror:
        variants.append((f"{take.name}_mirror", mirror_motion(motion)))
    results = []
    for name, variant in variants:
        feats, layout = motion_to_features(variant, data.root_joint)
        feats = feats[:frames].astype(np.float32)
        speed = _hand_speed(feats.astype(np.float64), layout, variant.skeleton, data.fps, hands)
        kept = [(a, b) for a, b in segments if speed[a:b].mean() >= min_speed]
        results.append(
            TakeResult(
                name=name,
                style=take.style,
                audio=speech[:frames],
                motion=feats,
                segments=kept,
                timing=timing,
                frames_total=frames,
                frames_silence=frames - speech_frames,
                static_dropped=len(segments) - len(kept),
                skeleton=variant.skeleton.to_dict(),
                full_skeleton=full.skeleton.to_dict(),
                layout=layout.to_dict(),
            )
        )
    return results


def _work(args: tuple[TakeSource, DataConfig, PrepareOptions]) -> tuple[str, list[TakeResult] | str]:
    """Process-pool entry: the take's results, or the one-line reason it was skipped (an unexpected error too:
    one take must not end the whole run)."""
    from gesturecast.model.core.threads import set_threads

    set_threads(1)
    take, data, options = args
    try:
        return take.name, prepare_take(take, data, options)
    except (InputFileError, OSError) as exc:
        return take.name, str(exc)
    except GesturecastError as exc:
        return take.name, f"{take.bvh}: {exc}"
    except Exception as exc:  # any other failure is reported as the take's reason, with its type
        detail = str(exc).splitlines()[0] if str(exc) else ""
        return take.name, f"{take.bvh}: cannot prepare this take ({type(exc).__name__}: {detail})"


@dataclass
class Summary:
    """Totals printed after preparation."""

    takes_kept: int = 0
    minutes_kept: float = 0.0
    minutes_silence: float = 0.0
    segments_static: int = 0
    skipped: list[tuple[str, str]] = field(default_factory=list)

    def table(self) -> str:
        """The summary table shown to the user."""
        rows = [
            ("takes kept", f"{self.takes_kept}"),
            ("minutes kept", f"{self.minutes_kept:.2f}"),
            ("minutes cut as silence", f"{self.minutes_silence:.2f}"),
            ("segments dropped as static", f"{self.segments_static}"),
            ("takes skipped", f"{len(self.skipped)}"),
        ]
        lines = [f"  {k:<28}{v:>10}" for k, v in rows]
        lines += [f"  skipped {name}: {why}" for name, why in self.skipped]
        return "\n".join(lines)


def prepare_dataset(
    fmt: str, src: str | Path, out: str | Path, data: DataConfig, options: PrepareOptions, force: bool = False
) -> Summary:
    """Prepare every take of `src` into `out` (written under a temporary name, renamed at the end). SIGTERM stops
    it like Ctrl-C: the worker processes are ended and the temporary folder removed."""
    with interrupt_on_signals():
        return _prepare(fmt, Path(src), Path(out), data, options, force)


def _prepare(fmt: str, src: Path, out: Path, data: DataConfig, options: PrepareOptions, force: bool) -> Summary:
    """The body of `prepare_dataset`."""
    if out.exists() and any(out.iterdir()) and not force:
        raise InputFileError(out, "output folder exists and is not empty (use --force to replace it)")
    takes = discover(fmt, src)
    results: list[TakeResult] = []
    summary = Summary()
    progress = Progress(len(takes), "prepare")
    jobs = [(t, data, options) for t in takes]
    workers = max(1, min(options.workers, len(takes)))
    with ProcessPoolExecutor(workers, initializer=_worker_signals) if workers > 1 else _Inline() as pool:
        try:
            with signals_deferred():  # the workers are forked here: a signal inside fork's hooks would be lost
                outcomes = pool.map(_work, jobs)
            for name, outcome in outcomes:
                if isinstance(outcome, str):
                    summary.skipped.append((name, outcome))
                    print(f"skipped {name}: {outcome}", file=sys.stderr, flush=True)
                else:
                    results.extend(outcome)
                progress.update(1, name)
        except BaseException:
            _end_workers(pool)
            raise
    progress.close()
    empty = len({r.name for r in results if not r.segments})
    results = [r for r in results if r.segments]
    if not results:
        raise GesturecastError(
            f"no usable take in {src}: {len(summary.skipped)} skipped (reasons above), "
            f"{empty} without a kept speech segment"
        )
    skeletons = {str(r.skeleton) for r in results}
    if len(skeletons) > 1:
        raise GesturecastError(
            f"takes in {src} have different skeletons after dropping joints; prepare them separately"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp: Path | None = None
    try:
        with signals_deferred():  # a signal while the folder is made is raised below, once `tmp` names it
            tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
        tmp.chmod(0o755)
        _write(tmp, results, data, options, summary)
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    return summary


def _write(root: Path, results: list[TakeResult], data: DataConfig, options: PrepareOptions, summary: Summary) -> None:
    (root / "shards").mkdir()
    entries = []
    kept_audio, kept_motion = [], []
    for r in results:
        shard = f"shards/{re.sub(r'[^A-Za-z0-9_.-]', '_', r.name)}.npz"
        np.savez_compressed(root / shard, audio=r.audio, motion=r.motion)
        kept = sum(b - a for a, b in r.segments)
        entries.append(
            {
                "name": r.name,
                "style": r.style,
                "shard": shard,
                "frames": r.frames_total,
                "segments": [list(s) for s in r.segments],
                "timing": r.timing,
                "minutes_kept": kept / data.fps / 60,
                "static_dropped": r.static_dropped,
            }
        )
        kept_audio += [r.audio[a:b] for a, b in r.segments]
        kept_motion += [r.motion[a:b] for a, b in r.segments]
        summary.takes_kept += 1
        summary.minutes_kept += kept / data.fps / 60
        summary.minutes_silence += r.frames_silence / data.fps / 60
        summary.segments_static += r.static_dropped
    motion = np.concatenate(kept_motion).astype(np.float64)
    first = results[0]
    skeleton = Skeleton.from_dict(first.skeleton)
    layout = FeatureLayout.from_dict(first.layout)
    scales = WorldScales.from_features(motion, layout, skeleton, data.fps)
    write_manifest(
        root,
        {
            "fps": data.fps,
            "skeleton": first.skeleton,
            "full_skeleton": first.full_skeleton,
            "layout": first.layout,
            "normalizers": {
                "audio": Normalizer.from_data(np.concatenate(kept_audio)).to_dict(),
                "motion": Normalizer.from_data(motion).to_dict(),
            },
            "world_scales": {"position": scales.position, "velocity": scales.velocity},
            "options": {
                "max_silence": options.max_silence if math.isfinite(options.max_silence) else None,
                "min_hand_speed": options.min_hand_speed,
                "hand_joints": list(options.hand_joints),
                "mirror": options.mirror,
                "drop": list(data.drop),
                "root_joint": data.root_joint,
            },
            "takes": entries,
            "skipped": [{"name": n, "reason": w} for n, w in summary.skipped],
        },
    )


def _worker_signals() -> None:
    """In a pool worker: ignore Ctrl-C (it reaches the whole process group; the parent ends the workers) and
    die on SIGTERM, not the parent's handler inherited through fork."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _end_workers(pool: ProcessPoolExecutor | _Inline) -> None:
    """Stop a pool at once (queued takes dropped, running ones killed), so no worker outlives an interrupted run.
    SIGKILL, not SIGTERM: a worker caught between fork and its initializer still has the parent's handler, which
    would print a traceback; the parent removes whatever a worker was writing. The pool's manager thread is joined
    last (it ends once it sees the workers gone): left running, it could close its wake-up pipe while the
    interpreter's exit writes to it, which prints an "Exception ignored" traceback."""
    if isinstance(pool, _Inline):
        return
    processes = list((pool._processes or {}).values())  # no public way to end running workers before 3.14
    manager = pool._executor_manager_thread  # shutdown(wait=False) forgets it, so a later shutdown cannot join it
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.kill()
    for process in processes:
        process.join()
    if manager is not None:
        manager.join()


class _Inline:
    """A stand-in for a process pool when one worker is enough (no process start-up cost)."""

    def __enter__(self) -> _Inline:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    @staticmethod
    def map(fn, jobs):
        return map(fn, jobs)
