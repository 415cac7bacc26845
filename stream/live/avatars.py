"""Many avatars in one process (`gesturecast stream --avatars FILE.toml`): the avatars file and its runner.

Each [[avatar]] has its own source, style, root mode, publishers (its own ports) and face, fingers, listening and
live control settings (LiveSettings; their defaults from the command line); they all run in one
FrameLoop (loop.py), where the avatars of one model are stepped by one BatchedGenerator call per frame. The
file is polled every second: avatars added to it join, removed ones leave, changed ones restart; a file that
no longer parses is reported and the running set kept. A file holds at most MAX_AVATARS avatars; no two may
record to one file or send to one UDP port (hosts resolved first, OSC and VMC alike) or listen on one TCP port.
With a control port (--control-osc) the process has one OSC control input for all avatars, read once per pass.
"""

from __future__ import annotations

import ipaddress
import math
import os
import re
import socket
import sys
import threading
import time
import zlib
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, TextIO

from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.core.toml_file import read_toml
from gesturecast.stream.live.batched import BatchedGenerator
from gesturecast.stream.live.energy import check_energy
from gesturecast.stream.live.engine import RunSummary
from gesturecast.stream.live.face import check_gaze, check_mouth_gain
from gesturecast.stream.live.loop import FrameLoop
from gesturecast.stream.live.session import SessionOptions, SharedModel, build_engine
from gesturecast.stream.live.streaming_generator import ROOT_MODES
from gesturecast.stream.wire.addresses import DEFAULT_HOST, DEFAULT_PORTS, TOKEN_VARIABLE, parse_hostport
from gesturecast.stream.wire.control_osc import AVATAR_PREFIX, OscAvatarControls, is_address_part
from gesturecast.stream.wire.ws_protocol import MAX_TEMPERATURE

#: How often the avatars file is checked for changes (s).
WATCH_PERIOD_S = 1.0
#: The most avatars one file may hold (docs/avatars.md: one core steps about 128 default-model avatars in time).
MAX_AVATARS = 256
#: The transport each destination key uses: two avatars may not share an address of one transport.
_TRANSPORTS = {"osc": "udp", "vmc": "udp", "ws": "tcp"}


@dataclass(frozen=True)
class LiveSettings:
    """An avatar's face, fingers, listening, energy, mouth_gain and gaze (values already checked). As the defaults of
    a file's avatars they are the command line's --no-face, --no-fingers, --no-listening, --energy, --mouth-gain and
    --gaze; an avatar without a face takes no mouth gain or gaze from them."""

    face: bool = True
    fingers: bool = True
    listening: bool = True
    energy: float = 1.0
    mouth_gain: float = 1.0
    gaze: tuple[float, float] = (0.0, 0.0)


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
    live: LiveSettings = LiveSettings()


_TYPES: dict[str, tuple[type, ...]] = {
    "name": (str,),
    "wav": (str,),
    "mic": (bool,),
    "device": (str, int),
    "loop": (bool,),
    "style": (str,),
    "seed": (int,),
    "temperature": (int, float),
    "root": (str,),
    "osc": (str,),
    "vmc": (str,),
    "ws": (str,),
    "record": (str,),
    "skeleton_map": (str,),
    "vmc_root": (bool,),
    "model": (str,),
    "face": (bool,),
    "fingers": (bool,),
    "listening": (bool,),
    "energy": (int, float),
    "mouth_gain": (int, float),
    "gaze": (list,),
}
_TOP_KEYS = ("model", "avatar")


def name_seed(name: str) -> int:
    """The seed of an avatar whose table gives none: a stable hash of its name (CRC-32), so the avatars of a file make
    different gesture choices, blinks and drift, and a file makes the same motion every run."""
    return zlib.crc32(name.encode("utf-8")) & 0x7FFFFFFF


def _line_of(text: str, name: str) -> int | None:
    """The line of an avatar's `name = "..."` (for error messages), if it can be found."""
    pattern = re.compile(r"^\s*name\s*=\s*[\"']" + re.escape(name) + r"[\"']", re.MULTILINE)
    found = pattern.search(text)
    return text.count("\n", 0, found.start()) + 1 if found else None


def _resolve(value: str | None, folder: Path, suffixes: tuple[str, ...] = ()) -> str | None:
    """A path relative to the avatars file's folder made absolute (only values ending in `suffixes`, if given)."""
    if value is None or (suffixes and not value.lower().endswith(suffixes)):
        return value
    path = Path(os.path.expanduser(value))  # "~nobody/x" stays as written (Path.expanduser would raise)
    return str(path if path.is_absolute() else folder / path)


def _live(entry: dict[str, Any], defaults: LiveSettings) -> LiveSettings:
    """The face, fingers, listening and live control values of a type-checked [[avatar]] table, `defaults` for the
    keys it does not set (a face-less avatar takes no default mouth gain or gaze); GesturecastError for a value
    out of range or a face control on an avatar without a face, as the command line refuses them."""
    face = entry.get("face", defaults.face)
    gaze = entry.get("gaze", defaults.gaze if face else (0.0, 0.0))
    if len(gaze) != 2 or any(isinstance(value, bool) or not isinstance(value, (int, float)) for value in gaze):
        raise GesturecastError(f"gaze must be [x, y], two numbers, got {gaze!r}")
    live = LiveSettings(
        face=face,
        fingers=entry.get("fingers", defaults.fingers),
        listening=entry.get("listening", defaults.listening),
        energy=check_energy(entry.get("energy", defaults.energy)),
        mouth_gain=check_mouth_gain(entry.get("mouth_gain", defaults.mouth_gain if face else 1.0)),
        gaze=check_gaze(*gaze),
    )
    without = "face = false" if "face" in entry else "--no-face"
    if live.mouth_gain != 1.0 and not face:
        raise GesturecastError(f"mouth_gain scales the face: it cannot go with {without}")
    if live.gaze != (0.0, 0.0) and not face:
        raise GesturecastError(f"gaze moves the face's eyes: it cannot go with {without}")
    return live


def _spec(
    entry: Any, number: int, path: Path, text: str, default_model: str | None, defaults: LiveSettings, osc: bool
) -> AvatarSpec:
    """Validate one [[avatar]] table into an AvatarSpec (InputFileError naming the file and the avatar); `osc`:
    the name must be able to stand in an OSC address (a control port is open)."""
    if not isinstance(entry, dict):
        raise InputFileError(path, f"avatar {number} must be a table ([[avatar]])")
    name = entry.get("name")
    if not isinstance(name, str) or not name.strip():
        raise InputFileError(path, f'avatar {number} needs a non-empty name = "..."')
    where, line = f"avatar {name!r}", _line_of(text, name)
    if osc and not is_address_part(name):
        raise InputFileError(
            path,
            f"{where}: with --control-osc the name is part of OSC addresses ({AVATAR_PREFIX}NAME/energy): use "
            "printable ASCII without spaces and # * , / ? [ ] { }",
            line,
        )
    unknown = sorted(set(entry) - set(_TYPES))
    if unknown:
        raise InputFileError(path, f"{where}: unknown key {unknown[0]!r} (known: {', '.join(_TYPES)})", line)
    for key, value in entry.items():
        types = _TYPES[key]
        if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
            raise InputFileError(
                path, f"{where}: {key} must be {' or '.join(t.__name__ for t in types)}, got {value!r}", line
            )
    if entry.get("mic", False) == ("wav" in entry):
        raise InputFileError(path, f'{where}: give exactly one source: wav = "FILE" or mic = true', line)
    if entry.get("root", "anchored") not in ROOT_MODES:
        raise InputFileError(path, f"{where}: root must be one of {', '.join(ROOT_MODES)}, got {entry['root']!r}", line)
    temperature = entry.get("temperature", 0.0)
    if not (math.isfinite(temperature) and 0 <= temperature <= MAX_TEMPERATURE):
        raise InputFileError(
            path, f"{where}: temperature must be a number from 0 to {MAX_TEMPERATURE:g}, got {temperature}", line
        )
    for key in DEFAULT_PORTS:
        if key in entry:
            try:
                parse_hostport(entry[key], DEFAULT_HOST, DEFAULT_PORTS[key])
            except GesturecastError as exc:
                raise InputFileError(path, f"{where}: {key}: {exc}", line) from None
    try:
        live = _live(entry, defaults)
    except GesturecastError as exc:
        raise InputFileError(path, f"{where}: {exc}", line) from None
    folder = path.parent
    settings = {field.name for field in fields(LiveSettings)}
    values = dict(
        {key: value for key, value in entry.items() if key not in settings},
        live=live,
        seed=entry.get("seed", name_seed(entry["name"])),
        device=str(entry["device"]) if "device" in entry else None,
        temperature=float(entry.get("temperature", 0.0)),
        wav=_resolve(entry.get("wav"), folder),
        record=_resolve(entry.get("record"), folder),
        style=_resolve(entry.get("style"), folder, (".bvh",)),
        skeleton_map=_resolve(entry.get("skeleton_map"), folder, (".toml",)),
        model=_resolve(entry.get("model", default_model), folder, (".pt",)),
    )
    return AvatarSpec(**values)


def _destinations(spec: AvatarSpec) -> list[tuple[str, tuple[str, int]]]:
    """The (protocol, (host, port)) pairs an avatar publishes to."""
    return [
        (key, parse_hostport(getattr(spec, key), DEFAULT_HOST, port))
        for key, port in DEFAULT_PORTS.items()
        if getattr(spec, key) is not None
    ]


def _addresses(host: str, port: int) -> set[str]:
    """The IP addresses `host` resolves to (so "localhost" and "127.0.0.1" compare equal); GesturecastError if none."""
    try:
        found = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
    except (OSError, UnicodeError) as exc:
        raise GesturecastError(f"cannot resolve host {host!r}: {exc}") from None
    return {str(ipaddress.ip_address(info[4][0].split("%")[0])) for info in found}


def _claims(spec: AvatarSpec) -> list[tuple[Any, str]]:
    """What an avatar must have to itself, each with how to say it: every (transport, address, port) it sends to
    or listens on, and the file it records to."""
    claims: list[tuple[Any, str]] = []
    for key, (host, port) in _destinations(spec):
        for address in sorted(_addresses(host, port)):
            claims.append(((_TRANSPORTS[key], address, port), f"{key} destination {host}:{port}"))
    if spec.record is not None:
        claims.append((("record", os.path.realpath(spec.record)), f"record file {spec.record}"))
    return claims


def parse_avatars(
    path: str | Path,
    default_model: str | None = None,
    defaults: LiveSettings | None = None,
    osc_names: bool = False,
) -> list[AvatarSpec]:
    """Read an avatars file: optional top-level `model`, then [[avatar]] tables with unique names and
    destinations; `defaults` for the face and live control keys an avatar does not set; `osc_names`: every name
    must be able to stand in an OSC address (see is_address_part). Every mistake is one InputFileError naming the
    file (and the line where known)."""
    defaults = LiveSettings() if defaults is None else defaults
    path = Path(path)
    data, text = read_toml(path)
    unknown = sorted(set(data) - set(_TOP_KEYS))
    if unknown:
        raise InputFileError(path, f"unknown key {unknown[0]!r} (top level: model, [[avatar]])")
    model = data.get("model", default_model)
    if model is not None and not isinstance(model, str):
        raise InputFileError(path, f"model must be a string, got {model!r}")
    entries = data.get("avatar", [])
    if not isinstance(entries, list):
        raise InputFileError(path, "avatars are [[avatar]] tables")
    if len(entries) > MAX_AVATARS:
        extra = entries[MAX_AVATARS]
        name = extra.get("name") if isinstance(extra, dict) else None
        raise InputFileError(
            path,
            f"avatar {MAX_AVATARS + 1} {name!r} is one too many: a file holds at most "
            f"{MAX_AVATARS} avatars ({len(entries)} given)",
            _line_of(text, name) if isinstance(name, str) else None,
        )
    specs = [_spec(entry, number, path, text, model, defaults, osc_names) for number, entry in enumerate(entries, 1)]
    seen: dict[Any, tuple[str, str]] = {}
    names: set[str] = set()
    for spec in specs:
        if spec.name in names:
            raise InputFileError(path, f"two avatars have the same name {spec.name!r}", _line_of(text, spec.name))
        names.add(spec.name)
        try:
            claims = _claims(spec)
        except GesturecastError as exc:
            raise InputFileError(path, f"avatar {spec.name!r}: {exc}", _line_of(text, spec.name)) from None
        for key, what in claims:
            if key in seen and seen[key][0] != spec.name:
                other, said = seen[key]
                reach = f": both reach {key[1]} port {key[2]} over {key[0].upper()}" if key[0] != "record" else ""
                raise InputFileError(
                    path,
                    f"avatars {other!r} and {spec.name!r} have the same {said}"
                    + ("" if said == what else f" ({spec.name!r}: {what})")
                    + reach,
                    _line_of(text, spec.name),
                )
            seen.setdefault(key, (spec.name, what))
    return specs


class AvatarRunner:
    """The avatars of a file in one frame loop: reads the file and turns its changes into joins and leaves.

    `model` is the checkpoint used by avatars that name none; `defaults`: the face, fingers, listening and live
    controls of avatars that do not set them; `fast` replays WAVs as fast as possible;
    `duration`: each avatar leaves after that many seconds of its audio; `control_osc`: (host, port) of the OSC
    control input of all the avatars (control_osc.OscAvatarControls). The run ends when stopped or
    when every avatar's source has ended (an empty file keeps it waiting for joins). Joins, leaves, file
    mistakes and recording failures are reported on `status`.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        model: str = "default",
        defaults: LiveSettings | None = None,
        fast: bool = False,
        duration: float | None = None,
        backend: str | None = None,
        precision: str = "fp32",
        watch: bool = True,
        status: TextIO | None = sys.stderr,
        control_osc: tuple[str, int] | None = None,
    ) -> None:
        if backend == "onnx":
            raise GesturecastError(
                "--avatars steps the numpy or torch backend in batches; --backend onnx is for one avatar"
            )
        self.path, self.default_model, self.fast = Path(path), model, fast
        self.defaults = LiveSettings() if defaults is None else defaults
        self.backend, self.precision, self.watch, self.status = backend, precision, watch, status
        self.loop = FrameLoop(duration)
        self._models: dict[str, SharedModel] = {}
        self._specs: dict[str, AvatarSpec] = {}
        self.lines: list[str] = []
        self._stamp = self._file_stamp()
        self._next_watch = time.monotonic() + WATCH_PERIOD_S
        self.controls: OscAvatarControls | None = None
        self._osc_names = control_osc is not None
        specs = self._parse()
        if not specs:
            raise InputFileError(self.path, "no [[avatar]] tables")
        try:
            if control_osc is not None:
                self.controls = OscAvatarControls(*control_osc)
                self.lines.append(
                    f"controls  <- udp://{self.controls.host}:{self.controls.port}  (OSC {AVATAR_PREFIX}NAME/style, "
                    "energy, mouth_gain, gaze; /gesturecast/style, ... for every avatar)"
                )
            for spec in specs:
                self.join(spec)
        except BaseException:
            self.close()
            raise

    @property
    def names(self) -> tuple[str, ...]:
        """The running avatars."""
        return self.loop.names

    @property
    def summaries(self) -> dict[str, RunSummary]:
        """The summary of every avatar that has left."""
        return self.loop.summaries

    def batch_of(self, name: str) -> BatchedGenerator:
        """The batched generator stepping avatar `name`."""
        return self.loop.batch_of(name)

    def _shared(self, spec: AvatarSpec) -> SharedModel:
        """The model, step backend and retargeters of an avatar's checkpoint (loaded once per checkpoint)."""
        key = spec.model or self.default_model
        if key not in self._models:
            self._models[key] = SharedModel.load(key, self.backend, self.precision)
        return self._models[key]

    def join(self, spec: AvatarSpec) -> None:
        """Open an avatar's source and publishers and add it to the loop (a fresh row of its model's batch)."""
        if spec.name in self.loop.names:
            raise GesturecastError(f"avatar {spec.name!r} is already running")
        shared = self._shared(spec)
        style = spec.style or next(iter(shared.model.styles), None)
        if style is None:
            raise GesturecastError(
                f'{shared.model.path} has no named styles: give avatar {spec.name!r} a style = "CLIP.bvh"'
            )
        options = SessionOptions(
            model=str(shared.model.path),
            style=style,
            wav=spec.wav,
            mic=spec.mic,
            device=spec.device,
            fast=self.fast,
            loop=spec.loop,
            osc=spec.osc,
            vmc=spec.vmc,
            ws=spec.ws,
            record=spec.record,
            root=spec.root,
            seed=spec.seed,
            temperature=spec.temperature,
            skeleton_map=spec.skeleton_map,
            vmc_root=spec.vmc_root,
            **asdict(spec.live),
            backend=self.backend,
            precision=self.precision,
            token=os.environ.get(TOKEN_VARIABLE) if spec.ws is not None else None,
        )
        engine, endpoints = build_engine(options, shared, status=self.status, progress=False)
        if self.controls is not None:  # a fresh mailbox: a re-joined avatar starts from its file values
            engine.control_sources.append(self.controls.attach(spec.name, engine.info.styles))
        self.loop.join(spec.name, engine)
        self._specs[spec.name] = spec
        self.lines.extend(f"{spec.name}: {line}" for line in endpoints.lines())

    def leave(self, name: str) -> RunSummary:
        """Remove a running avatar: free its batch row, close its source, publishers and recorder."""
        return self.loop.leave(name)

    def close(self) -> None:
        """Let every avatar leave and close the control input (idempotent)."""
        self.loop.close()
        if self.controls is not None:
            self.controls.close()

    def run(self, stop: threading.Event | None = None) -> dict[str, RunSummary]:
        """The frame loop, the control input read and the file checked every WATCH_PERIOD_S between passes;
        returns each avatar's summary."""
        try:
            return self.loop.run(stop, between=self._between)
        finally:
            self.close()

    def _between(self) -> None:
        """Before each pass: hand the controls that came to their avatars, and check the file if WATCH_PERIOD_S
        has passed since the last check."""
        if self.controls is not None:
            self.controls.read()
        if self.watch and time.monotonic() >= self._next_watch:
            self.reload_if_changed()

    def reload_if_changed(self) -> None:
        """If the file changed: join new avatars, let removed ones leave, restart changed ones. A file with
        mistakes (or an avatar that cannot open) is reported on `status`; the others keep running."""
        self._next_watch = time.monotonic() + WATCH_PERIOD_S
        stamp = self._file_stamp()
        if stamp == self._stamp:
            return
        self._stamp = stamp
        try:
            specs = {spec.name: spec for spec in self._parse()}
        except GesturecastError as exc:
            self._say(f"{exc}; keeping the running avatars")
            return
        for name in [n for n in self.loop.names if specs.get(n) != self._specs[n]]:
            self.leave(name)
            self._say(f"avatar {name!r} left")
        for name, spec in specs.items():
            if name not in self.loop.names:
                try:
                    self.join(spec)
                    self._say(f"avatar {name!r} joined")
                except GesturecastError as exc:
                    self._say(f"avatar {name!r} could not join: {exc}")

    def _parse(self) -> list[AvatarSpec]:
        """The avatars of the file (InputFileError for a mistake)."""
        return parse_avatars(self.path, self.default_model, self.defaults, self._osc_names)

    def _file_stamp(self) -> tuple[int, int] | None:
        """(mtime ns, size) of the avatars file, None while it is missing."""
        try:
            info = self.path.stat()
        except OSError:
            return None
        return info.st_mtime_ns, info.st_size

    def _say(self, line: str) -> None:
        """A status line (joins, leaves, file mistakes)."""
        if self.status is not None:
            self.status.write(line + "\n")
            self.status.flush()


def summary_text(summaries: dict[str, RunSummary]) -> str:
    """One block per avatar, as printed when the run ends."""
    return "\n".join(f"{name}: {summary.text()}" for name, summary in summaries.items())
