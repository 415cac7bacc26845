"""Many avatars in one process (`gesturecast stream --avatars FILE.toml`): the avatars file and its runner.

Each [[avatar]] has its own source, style, root mode and publishers (its own ports); all avatars of one
model are stepped by one BatchedGenerator call per frame. The file is polled every second: avatars
added to it join, removed ones leave, changed ones restart; a file that no longer parses is reported
and the running set kept. Pacing: a batch steps when every avatar has its next frame's audio; an
avatar whose audio is late by more than one frame period is held so the others go on (see batched.py).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import threading
import time
import tomllib
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.stream.live.batched import BatchedGenerator
from gesturecast.stream.live.engine import Engine, RunSummary, fill_many
from gesturecast.stream.wire.frame import Frame, parse_hostport
from gesturecast.stream.live.generator import ROOT_MODES, Pose, StreamingGenerator, make_step_backend
from gesturecast.stream.live.retarget import Retargeter
from gesturecast.stream.live.session import (DEFAULT_HOST, OSC_PORT, VMC_PORT, WS_PORT, SessionOptions,
                                        build_engine)
from gesturecast.stream.live.sources import AudioBlock

#: How often the avatars file is checked for changes (s).
WATCH_PERIOD_S = 1.0
#: How long the loop sleeps when no source had audio and nothing was stepped (s).
IDLE_SLEEP_S = 0.002
TOKEN_VARIABLE = "GESTURECAST_TOKEN"
_DEFAULT_PORTS = {"osc": OSC_PORT, "vmc": VMC_PORT, "ws": WS_PORT}
_SINGLE_AVATAR_FLAGS = ("osc", "vmc", "ws", "record", "style", "token", "skeleton_map")


@dataclass(frozen=True)
class AvatarSpec:
    """One [[avatar]] of the file (paths already made absolute, relative ones from the file's folder)."""

    name: str
    wav: str | None = None
    mic: bool = False
    device: str | None = None
    loop: bool = False
    style: str | None = None
    seed: int = 0
    temperature: float = 0.0
    root: str = "anchored"
    osc: str | None = None
    vmc: str | None = None
    ws: str | None = None
    record: str | None = None
    skeleton_map: str | None = None
    vmc_root: bool = True
    model: str | None = None


_TYPES: dict[str, tuple[type, ...]] = {
    "name": (str,), "wav": (str,), "mic": (bool,), "device": (str, int), "loop": (bool,), "style": (str,),
    "seed": (int,), "temperature": (int, float), "root": (str,), "osc": (str,), "vmc": (str,), "ws": (str,),
    "record": (str,), "skeleton_map": (str,), "vmc_root": (bool,), "model": (str,),
}
_TOP_KEYS = ("model", "avatar")


def _line_of(text: str, name: str) -> int | None:
    """The line of an avatar's `name = "..."` (for error messages), if it can be found."""
    pattern = re.compile(r"^\s*name\s*=\s*[\"']" + re.escape(name) + r"[\"']", re.MULTILINE)
    found = pattern.search(text)
    return text.count("\n", 0, found.start()) + 1 if found else None


def _resolve(value: str | None, folder: Path, suffixes: tuple[str, ...] = ()) -> str | None:
    """A path relative to the avatars file's folder made absolute (only values ending in `suffixes`, if given)."""
    if value is None or (suffixes and not value.lower().endswith(suffixes)):
        return value
    path = Path(value).expanduser()
    return str(path if path.is_absolute() else folder / path)


def _spec(entry: Any, number: int, path: Path, text: str, default_model: str | None) -> AvatarSpec:
    """Validate one [[avatar]] table into an AvatarSpec (InputFileError naming the file and the avatar)."""
    if not isinstance(entry, dict):
        raise InputFileError(path, f"avatar {number} must be a table ([[avatar]])")
    name = entry.get("name")
    if not isinstance(name, str) or not name.strip():
        raise InputFileError(path, f"avatar {number} needs a non-empty name = \"...\"")
    where, line = f"avatar {name!r}", _line_of(text, name)
    unknown = sorted(set(entry) - set(_TYPES))
    if unknown:
        raise InputFileError(path, f"{where}: unknown key {unknown[0]!r} (known: {', '.join(_TYPES)})", line)
    for key, value in entry.items():
        types = _TYPES[key]
        if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
            raise InputFileError(path, f"{where}: {key} must be {' or '.join(t.__name__ for t in types)}, "
                                       f"got {value!r}", line)
    if entry.get("mic", False) == ("wav" in entry):
        raise InputFileError(path, f"{where}: give exactly one source: wav = \"FILE\" or mic = true", line)
    if entry.get("root", "anchored") not in ROOT_MODES:
        raise InputFileError(path, f"{where}: root must be one of {', '.join(ROOT_MODES)}, got {entry['root']!r}",
                             line)
    if entry.get("temperature", 0.0) < 0:
        raise InputFileError(path, f"{where}: temperature must be >= 0", line)
    for key in _DEFAULT_PORTS:
        if key in entry:
            try:
                parse_hostport(entry[key], DEFAULT_HOST, _DEFAULT_PORTS[key])
            except GesturecastError as exc:
                raise InputFileError(path, f"{where}: {key}: {exc}", line) from None
    folder = path.parent
    values = dict(entry, device=str(entry["device"]) if "device" in entry else None,
                  temperature=float(entry.get("temperature", 0.0)),
                  wav=_resolve(entry.get("wav"), folder), record=_resolve(entry.get("record"), folder),
                  style=_resolve(entry.get("style"), folder, (".bvh",)),
                  skeleton_map=_resolve(entry.get("skeleton_map"), folder, (".toml",)),
                  model=_resolve(entry.get("model", default_model), folder, (".pt",)))
    return AvatarSpec(**values)


def _destinations(spec: AvatarSpec) -> list[tuple[str, tuple[str, int]]]:
    """The (protocol, (host, port)) pairs an avatar publishes to."""
    return [(key, parse_hostport(getattr(spec, key), DEFAULT_HOST, port))
            for key, port in _DEFAULT_PORTS.items() if getattr(spec, key) is not None]


def parse_avatars(path: str | Path, default_model: str | None = None) -> list[AvatarSpec]:
    """Read an avatars file: optional top-level `model`, then [[avatar]] tables with unique names and
    destinations. Every mistake is one InputFileError naming the file (and the line where known)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(path, f"cannot read the avatars file: {getattr(exc, 'strerror', None) or exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        found = re.search(r"\(at line (\d+)", str(exc))
        raise InputFileError(path, f"not valid TOML: {str(exc).split(' (at line')[0]}",
                             int(found.group(1)) if found else None) from None
    unknown = sorted(set(data) - set(_TOP_KEYS))
    if unknown:
        raise InputFileError(path, f"unknown key {unknown[0]!r} (top level: model, [[avatar]])")
    model = data.get("model", default_model)
    if model is not None and not isinstance(model, str):
        raise InputFileError(path, f"model must be a string, got {model!r}")
    entries = data.get("avatar", [])
    if not isinstance(entries, list):
        raise InputFileError(path, "avatars are [[avatar]] tables")
    specs = [_spec(entry, number, path, text, model) for number, entry in enumerate(entries, 1)]
    seen: dict[Any, str] = {}
    for spec in specs:
        for key in [("name", spec.name)] + _destinations(spec):
            if key in seen:
                what = "name" if key[0] == "name" else f"{key[0]} destination {key[1][0]}:{key[1][1]}"
                raise InputFileError(path, f"avatars {seen[key]!r} and {spec.name!r} have the same {what}",
                                     _line_of(text, spec.name))
            seen[key] = spec.name
    return specs


@dataclass
class _Avatar:
    """A running avatar: its spec, its engine (source, publishers, recorder, controls), its batch and
    the arrival times of its frames that are queued but not stepped yet."""

    spec: AvatarSpec
    engine: Engine
    batch: BatchedGenerator
    arrivals: deque[float] = field(default_factory=deque)


class AvatarRunner:
    """Runs the avatars of a file until stopped; avatars join and leave as the file changes.

    `model` is the checkpoint used by avatars that name none; `fast` replays WAVs as fast as possible;
    `duration`: each avatar leaves after that many seconds of its audio. The run ends when stopped or
    when every avatar's source has ended (an empty file keeps it waiting for joins).
    """

    def __init__(self, path: str | Path, *, model: str = "default", fast: bool = False,
                 duration: float | None = None, backend: str | None = None, precision: str = "fp32",
                 watch: bool = True, status: TextIO | None = sys.stderr) -> None:
        if backend == "onnx":
            raise GesturecastError("--avatars steps the numpy or torch backend in batches; --backend onnx is for one "
                                   "avatar")
        self.path, self.default_model, self.fast, self.duration = Path(path), model, fast, duration
        self.backend, self.precision, self.watch, self.status = backend, precision, watch, status
        self._models: dict[str, PretrainedModel] = {}
        self._batches: dict[str, BatchedGenerator] = {}
        self._retargeters: dict[tuple[str, str | None], Retargeter] = {}
        self._avatars: dict[str, _Avatar] = {}
        self.summaries: dict[str, RunSummary] = {}
        self.lines: list[str] = []
        self._ended_any = False
        self._stamp = self._file_stamp()
        self._next_watch = time.monotonic() + WATCH_PERIOD_S
        specs = parse_avatars(self.path, model)
        if not specs:
            raise InputFileError(self.path, "no [[avatar]] tables")
        try:
            for spec in specs:
                self.join(spec)
        except BaseException:
            self.close()
            raise

    @property
    def names(self) -> tuple[str, ...]:
        """The running avatars."""
        return tuple(self._avatars)

    def batch_of(self, name: str) -> BatchedGenerator:
        """The batched generator stepping avatar `name`."""
        return self._avatars[name].batch

    def _model(self, spec: AvatarSpec) -> tuple[str, PretrainedModel, BatchedGenerator]:
        """The shared model and batch of an avatar's checkpoint (loaded once per checkpoint)."""
        key = spec.model or self.default_model
        if key not in self._models:
            model = PretrainedModel.load(key)
            self._models[key] = model
            self._batches[key] = BatchedGenerator(model, make_step_backend(model, self.backend, self.precision))
        return key, self._models[key], self._batches[key]

    def join(self, spec: AvatarSpec) -> None:
        """Open an avatar's source and publishers and add it to its model's batch with a fresh state row."""
        if spec.name in self._avatars:
            raise GesturecastError(f"avatar {spec.name!r} is already running")
        key, model, batch = self._model(spec)
        style = spec.style or next(iter(model.styles), None)
        if style is None:
            raise GesturecastError(f"{model.path} has no named styles: give avatar {spec.name!r} a style = \"CLIP.bvh\"")
        generator = StreamingGenerator(model, style, seed=spec.seed, temperature=spec.temperature,
                                       root_mode=spec.root)
        options = SessionOptions(model=str(model.path), style=style, wav=spec.wav, mic=spec.mic, device=spec.device,
                                 fast=self.fast, loop=spec.loop, osc=spec.osc, vmc=spec.vmc, ws=spec.ws,
                                 record=spec.record, root=spec.root, seed=spec.seed, skeleton_map=spec.skeleton_map,
                                 vmc_root=spec.vmc_root,
                                 token=os.environ.get(TOKEN_VARIABLE) if spec.ws is not None else None)
        engine, lines = build_engine(options, model=model)
        engine.generator = generator  # the engine's controls now act on the lane the batch steps
        engine.status = None
        if engine.retargeter is not None:  # one per model and map, so fill_many retargets them in one call
            engine.retargeter = self._retargeters.setdefault((key, spec.skeleton_map), engine.retargeter)
        batch.add(spec.name, generator)
        self._avatars[spec.name] = _Avatar(spec, engine, batch)
        self.lines.extend(f"{spec.name}: {line}" for line in lines)

    def leave(self, name: str) -> RunSummary:
        """Remove a running avatar: free its batch row, close its source, publishers and recorder."""
        avatar = self._avatars.pop(name)
        avatar.batch.remove(name)
        summary = avatar.engine.summary
        summary.latency_p50_ms, summary.latency_p99_ms = avatar.engine.latency.percentiles()
        summary.wall_seconds = time.monotonic() - summary.first_frame_at if summary.frames else 0.0
        summary.controls_dropped = avatar.engine.inbox.dropped
        avatar.engine.close()
        self.summaries[name] = summary
        return summary

    def close(self) -> None:
        """Let every avatar leave."""
        for name in list(self._avatars):
            self.leave(name)

    def run(self, stop: threading.Event | None = None) -> dict[str, RunSummary]:
        """The frame loop: read every source, step each batch when ready, publish; returns each avatar's summary."""
        stop = stop or threading.Event()
        try:
            while not stop.is_set():
                if self.watch and time.monotonic() >= self._next_watch:
                    self.reload_if_changed()
                busy = self._read_sources()
                busy = self._step_batches() or busy
                self._retire_ended()
                if not self._avatars and self._ended_any:
                    break
                if not busy:
                    time.sleep(IDLE_SLEEP_S)
        finally:
            self.close()
        return self.summaries

    def reload_if_changed(self) -> None:
        """If the file changed: join new avatars, let removed ones leave, restart changed ones. A file with
        mistakes (or an avatar that cannot open) is reported on `status`; the others keep running."""
        self._next_watch = time.monotonic() + WATCH_PERIOD_S
        stamp = self._file_stamp()
        if stamp == self._stamp:
            return
        self._stamp = stamp
        try:
            specs = {spec.name: spec for spec in parse_avatars(self.path, self.default_model)}
        except GesturecastError as exc:
            self._say(f"{exc}; keeping the running avatars")
            return
        for name in [n for n, a in self._avatars.items() if specs.get(n) != a.spec]:
            self.leave(name)
            self._say(f"avatar {name!r} left")
        for name, spec in specs.items():
            if name not in self._avatars:
                try:
                    self.join(spec)
                    self._say(f"avatar {name!r} joined")
                except GesturecastError as exc:
                    self._say(f"avatar {name!r} could not join: {exc}")

    def _file_stamp(self) -> tuple[int, int] | None:
        """(mtime ns, size) of the avatars file, None while it is missing."""
        try:
            info = self.path.stat()
        except OSError:
            return None
        return info.st_mtime_ns, info.st_size

    def _read_sources(self) -> bool:
        """One non-blocking read per avatar; features are extracted (together for the avatars of one model) and
        queued. True if any audio came."""
        heard: dict[BatchedGenerator, dict[str, AudioBlock]] = {}
        for name, avatar in self._avatars.items():
            block = avatar.engine.source.read(timeout=0)
            if block is not None:
                avatar.engine.apply_controls()
                heard.setdefault(avatar.batch, {})[name] = block
        for batch, blocks in heard.items():
            counts = batch.push_many({name: block.samples for name, block in blocks.items()})
            for name, block in blocks.items():
                self._avatars[name].arrivals.extend([block.arrival_time] * counts[name])
        return bool(heard)

    def _step_batches(self) -> bool:
        """Step every batch that is ready, or whose oldest queued frame waited a frame period (holding
        the avatars without audio); publish the poses. True if anything was stepped."""
        stepped = False
        for batch in self._batches.values():
            while batch.names:
                if not batch.ready():
                    oldest = min((self._avatars[n].arrivals[0] for n in batch.names if self._avatars[n].arrivals),
                                 default=None)
                    if oldest is None or time.monotonic() - oldest < 1.0 / batch.model.fps:
                        break
                poses = batch.step(hold_missing=True)
                avatars = [self._avatars[name] for name in poses]
                frames = fill_many([avatar.engine for avatar in avatars], list(poses.values()))
                for avatar, pose, frame in zip(avatars, poses.values(), frames):
                    self._publish(avatar, pose, frame)
                stepped = True
        return stepped

    def _publish(self, avatar: _Avatar, pose: Pose, frame: Frame) -> None:
        """Hand one pose, filled into its frame, to the avatar's publishers and recorder and count it."""
        engine, summary = avatar.engine, avatar.engine.summary
        for publisher in engine.publishers:
            publisher.publish(frame)
        engine.latency.add((time.monotonic() - avatar.arrivals.popleft()) * 1000.0)
        if engine.recorder is not None:
            engine.recorder.add(pose.local_rotations, pose.local_positions)
        if summary.frames == 0:
            summary.first_frame_at = time.monotonic()
        summary.frames += 1
        summary.audio_seconds = pose.time

    def _retire_ended(self) -> None:
        """Avatars whose source ended (all its frames published) or that reached `duration` leave."""
        for name, avatar in list(self._avatars.items()):
            done = avatar.engine.source.ended and not avatar.batch.pending(name)
            if done or (self.duration is not None and avatar.engine.summary.audio_seconds >= self.duration):
                self.leave(name)
                self._ended_any = True

    def _say(self, line: str) -> None:
        """A status line (joins, leaves, file mistakes)."""
        if self.status is not None:
            self.status.write(line + "\n")
            self.status.flush()


def summary_text(summaries: dict[str, RunSummary]) -> str:
    """One block per avatar, as printed when the run ends."""
    return "\n".join(f"{name}: {summary.text()}" for name, summary in summaries.items())


def run_from_args(args: argparse.Namespace) -> int:
    """`gesturecast stream --avatars FILE.toml`: run the avatars file until it ends or Ctrl-C."""
    import signal

    given = [flag for flag in _SINGLE_AVATAR_FLAGS if getattr(args, flag, None) is not None]
    if given:
        raise GesturecastError(f"--{given[0].replace('_', '-')} is per avatar with --avatars: set it in the file")
    runner = AvatarRunner(args.avatars, model=args.model, fast=args.fast, duration=args.duration,
                          backend=args.backend, precision=args.precision)
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    for line in runner.lines:
        print(line, flush=True)
    summaries = runner.run(stop)
    print(summary_text(summaries), flush=True)
    return 0
