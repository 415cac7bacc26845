"""`gesturecast monitor`: receive a live stream (raw OSC, VMC or WebSocket) and report what arrives.

Once a second it prints the frame rate, delay, jitter, gaps and datagram sizes, and a summary on exit;
optionally it plots selected joints' world positions over stream time as a PNG (a small rasteriser here,
the PNG encoding of gesturecast.model.core.png: no plotting library needed).

What "delay" means. No transport carries the sender's wall clock, only each frame's stream time: seconds of
audio since the stream started (raw OSC: the `f` after the frame index in every message; VMC: /VMC/Ext/T;
WebSocket: the frame header's time). The monitor takes transit = arrival on its own monotonic clock − stream
time and reports delay = transit − the smallest transit seen so far, i.e. how much later than the
least-delayed frame each frame arrived: pacing and generation bursts, scheduling and socket queueing. The
constant part (audio block buffering, model step) is invisible to a receiver; `gesturecast stream` prints
it. Jitter is the mean |Δtransit| of consecutive frames (RFC 3550's D), 0 for a perfect 30 fps clock. When
stream time runs faster than the clock (a `--fast` replay) delays mean nothing and the report says so.

Frames and gaps. Raw OSC frames are reassembled from their chunks by index (complete = J rotations and J
positions); WebSocket frames are one message each; VMC frames end at /VMC/Ext/T and have no index, so the
monitor uses round(T × fps). Gaps are jumps in the index; a frame missing a chunk counts as incomplete.
"""

from __future__ import annotations

import collections
import contextlib
import json
import math
import socket
import threading
import time
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Protocol, TextIO

import numpy as np

from gesturecast.model.core.atomic import atomic_write
from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.core.png import encode_png
from gesturecast.model.geometry.rotations import quat_apply, quat_mul
from gesturecast.stream.wire.frame import parse_hostport
from gesturecast.stream.wire.osc_codec import OscDecodeError, OscMessage, decode_packet, iter_messages
from gesturecast.stream.wire.osc_publisher import (
    FRAME_ADDRESS,
    MAX_DATAGRAM,
    POSITIONS_ADDRESS,
    ROOT_ADDRESS,
    ROTATIONS_ADDRESS,
    SKELETON_ADDRESS,
)
from gesturecast.stream.live.retarget import HUMANOID_TREE
from gesturecast.stream.wire.vmc_publisher import BONE_ADDRESS as VMC_BONE
from gesturecast.stream.wire.vmc_publisher import ROOT_ADDRESS as VMC_ROOT
from gesturecast.stream.wire.vmc_publisher import TIME_ADDRESS as VMC_TIME
from gesturecast.stream.wire.ws_protocol import ProtocolError, decode_frame

TRANSPORTS = ("osc", "vmc", "ws")
DEFAULT_PORTS = {"osc": 9000, "vmc": 39539, "ws": 8765}
DEFAULT_JOINTS = ("Head", "LeftHand", "RightHand")
REORDER_WINDOW = 2  # raw OSC: a frame still missing chunks when a frame this much newer arrives is incomplete
RESTART_BACKWARDS = 300  # an index this far behind the expected one means the sender restarted
PLOT_FRAMES = 30 * 600  # the plot keeps the most recent ten minutes at 30 fps
FASTER_THAN_REALTIME = 1.25  # stream time per wall second above which delays are not reported
RECEIVE_BUFFER = 4 * 1024 * 1024
BATCH = 1024  # at most this many WebSocket messages per receive() call, so the status line keeps its pace


@dataclass
class FrameArrival:
    """One received frame: where it sits in the stream, when it arrived, what it cost on the wire."""

    index: int
    time: float  # stream seconds; NaN when the transport did not say
    arrival: float  # monotonic seconds when its last part arrived
    datagrams: int  # datagrams (WebSocket: messages) that carried it
    size: int  # their bytes
    largest: int  # the largest of them, bytes
    joints: int  # joints (VMC: bones) it carried
    complete: bool = True
    sample: np.ndarray | None = None  # what the plot needs of this frame (transport-specific), if asked


class JointSelection:
    """The joints asked for on the command line, matched (case-insensitively) once the stream names its joints."""

    def __init__(self, requested: Sequence[str]) -> None:
        self.requested = tuple(requested)
        self.resolved = False
        self.indices: tuple[int, ...] = ()
        self.names: tuple[str, ...] = ()
        self.missing: tuple[str, ...] = ()
        self.available: tuple[str, ...] = ()

    def resolve(self, names: Sequence[str]) -> None:
        """Match the request against the stream's joint names (the first call wins)."""
        if self.resolved:
            return
        lookup = {name.lower(): index for index, name in enumerate(names)}
        self.indices = tuple(lookup[name.lower()] for name in self.requested if name.lower() in lookup)
        self.names = tuple(names[index] for index in self.indices)
        self.missing = tuple(name for name in self.requested if name.lower() not in lookup)
        self.available = tuple(names)
        self.resolved = True

    def narrow(self, usable: Collection[str]) -> None:
        """Drop matched joints that cannot be plotted (not in `usable`); they are reported as missing."""
        dropped = [name for name in self.names if name not in usable]
        self.indices = tuple(i for i, name in zip(self.indices, self.names) if name in usable)
        self.names = tuple(name for name in self.names if name in usable)
        self.missing += tuple(dropped)

    def note(self) -> str:
        """A line naming the requested joints the stream does not have (empty when all matched)."""
        if not self.missing:
            return ""
        known = ", ".join(self.available[:40]) + (" ..." if len(self.available) > 40 else "")
        return f"--joints: not in this stream: {', '.join(self.missing)} (it has: {known})"


class Assembler(Protocol):
    """Turns what one transport receives into frames; `names` are the joint names once known."""

    transport: str
    names: tuple[str, ...]
    style: str
    undecodable: int
    foreign: int

    def feed(self, payload: bytes | str, arrival: float) -> list[FrameArrival]: ...

    def flush(self, arrival: float) -> list[FrameArrival]: ...

    def plot_positions(self, samples: np.ndarray) -> np.ndarray: ...


# ---------------------------------------------------------------- raw OSC


_OSC_LAYOUTS = {  # address: (fixed leading type tags, repeated unit)
    FRAME_ADDRESS: ("ififs", ""),
    ROOT_ADDRESS: ("if" + "f" * 7, ""),
    ROTATIONS_ADDRESS: ("ifi", "ffff"),
    POSITIONS_ADDRESS: ("ifi", "fff"),
    SKELETON_ADDRESS: ("ifii", "si"),
}


def tags_match(tags: str, prefix: str, unit: str) -> bool:
    """True when `tags` is `prefix` followed by whole repetitions of `unit` (nothing more when unit is empty)."""
    if not tags.startswith(prefix):
        return False
    rest = tags[len(prefix):]
    if not unit:
        return not rest
    return len(rest) % len(unit) == 0 and rest == unit * (len(rest) // len(unit))


@dataclass
class _OscPending:
    """The parts of one raw OSC frame received so far."""

    index: int
    time: float = math.nan
    joints: int = -1
    rotations: int = 0
    positions: int = 0
    chunks: list[tuple[int, tuple]] = field(default_factory=list)
    datagrams: int = 0
    size: int = 0
    largest: int = 0


class OscAssembler:
    """Reassembles /gesturecast/... datagrams into frames by index (docs/osc-address-space.md)."""

    transport = "raw OSC"

    def __init__(self, selection: JointSelection | None = None) -> None:
        self.selection = selection
        self.names: tuple[str, ...] = ()
        self.style = ""
        self.undecodable = 0
        self.foreign = 0
        self._skeleton: list[str | None] = []
        self._pending: dict[int, _OscPending] = {}
        self._newest = -1

    def feed(self, payload: bytes | str, arrival: float) -> list[FrameArrival]:
        """Decode one datagram; return the frames it completed (or pushed out incomplete)."""
        try:
            messages = list(iter_messages(decode_packet(bytes(payload))))
        except OscDecodeError:
            self.undecodable += 1
            return []
        done: list[FrameArrival] = []
        counted = False
        for message in messages:
            layout = _OSC_LAYOUTS.get(message.address)
            if layout is None or not tags_match(message.typetags, *layout):
                self.foreign += 1
                continue
            pending = self._pending_for(int(message.args[0]), arrival, done)
            if not counted:
                pending.datagrams, pending.size = pending.datagrams + 1, pending.size + len(payload)
                pending.largest, counted = max(pending.largest, len(payload)), True
            self._apply(pending, message)
            if pending.joints >= 0 and pending.rotations == pending.joints == pending.positions:
                done.append(self._finish(self._pending.pop(pending.index), arrival, complete=True))
        return done

    def flush(self, arrival: float) -> list[FrameArrival]:
        """Every frame still waiting for chunks, as incomplete frames (at the end of monitoring)."""
        frames = [self._finish(pending, arrival, complete=False) for _, pending in sorted(self._pending.items())]
        self._pending.clear()
        return frames

    def plot_positions(self, samples: np.ndarray) -> np.ndarray:
        """Samples are already the selected joints' world positions, (N, K, 3) metres."""
        return samples

    def _pending_for(self, index: int, arrival: float, done: list[FrameArrival]) -> _OscPending:
        """The pending frame `index`; older frames that can no longer complete are pushed out to `done`."""
        if index < self._newest - RESTART_BACKWARDS:
            done.extend(self.flush(arrival))
            self._newest = index
        if index > self._newest:
            self._newest = index
            for stale in [key for key in self._pending if key < index - REORDER_WINDOW]:
                done.append(self._finish(self._pending.pop(stale), arrival, complete=False))
        return self._pending.setdefault(index, _OscPending(index))

    def _apply(self, pending: _OscPending, message: OscMessage) -> None:
        """Record one well-formed message in its frame."""
        args = message.args
        pending.time = float(args[1])
        if message.address == FRAME_ADDRESS:
            pending.joints, self.style = int(args[2]), str(args[4])
        elif message.address == ROTATIONS_ADDRESS:
            pending.rotations += (len(args) - 3) // 4
        elif message.address == POSITIONS_ADDRESS:
            pending.positions += (len(args) - 3) // 3
            pending.chunks.append((int(args[2]), args[3:]))
        elif message.address == SKELETON_ADDRESS:
            self._read_skeleton(args)

    def _read_skeleton(self, args: tuple) -> None:
        """Fill joint names from one /gesturecast/skeleton chunk; resolve the selection once all are known."""
        count, first, pairs = int(args[2]), int(args[3]), args[4:]
        if len(self._skeleton) != count:
            self._skeleton = [None] * count
        for offset in range(0, len(pairs), 2):
            if 0 <= first + offset // 2 < count:
                self._skeleton[first + offset // 2] = str(pairs[offset])
        if not self.names and count and all(name is not None for name in self._skeleton):
            self.names = tuple(str(name) for name in self._skeleton)
            if self.selection is not None:
                self.selection.resolve(self.names)

    def _finish(self, pending: _OscPending, arrival: float, complete: bool) -> FrameArrival:
        """The FrameArrival of a pending frame, with the selected joints' positions when complete."""
        sample = None
        indices = self.selection.indices if self.selection is not None else ()
        if complete and indices and max(indices) < pending.joints:
            positions = np.zeros((pending.joints, 3))
            for first, values in pending.chunks:
                rows = np.asarray(values, dtype=float).reshape(-1, 3)
                positions[first : first + len(rows)] = rows[: max(0, pending.joints - first)]
            sample = positions[list(indices)]
        return FrameArrival(pending.index, pending.time, arrival, pending.datagrams, pending.size, pending.largest,
                            max(pending.joints, 0), complete, sample)


# ---------------------------------------------------------------- VMC

_TREE_PARENT = dict(HUMANOID_TREE)
_TREE_ORDER = {bone: order for order, (bone, _) in enumerate(HUMANOID_TREE)}
_IDENTITY_ROW = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)  # Unity position xyz, quaternion xyzw


def fk_plan(present: Collection[str], selected: Sequence[str]) -> tuple[tuple[str, ...], tuple[int, ...]]:
    """The humanoid bones forward kinematics must visit to place `selected` (the present ones among them and
    their ancestors, parents first) and each one's parent's position in that list (-1: the VMC root)."""
    needed: set[str] = set()
    for bone in selected:
        current: str | None = bone if bone in _TREE_PARENT else None
        while current is not None:
            if current in present:
                needed.add(current)
            current = _TREE_PARENT[current]
    order = tuple(sorted(needed, key=_TREE_ORDER.__getitem__))
    parents = []
    for bone in order:
        parent = _TREE_PARENT[bone]
        while parent is not None and parent not in needed:
            parent = _TREE_PARENT[parent]
        parents.append(-1 if parent is None else order.index(parent))
    return order, tuple(parents)


def vmc_world_positions(rows: np.ndarray, parents: Sequence[int]) -> np.ndarray:
    """World positions (N, B, 3), right-handed metres, of B bones from VMC rows (N, 1 + B, 7): row 0 the root,
    then each bone's Unity local position xyz and rotation xyzw; batched over frames, one step per bone."""
    positions = rows[..., :3] * np.array([-1.0, 1.0, 1.0])  # undo the publisher's X mirror
    rotations = rows[..., [6, 3, 4, 5]] * np.array([1.0, 1.0, -1.0, -1.0])  # Unity xyzw -> right-handed wxyz
    world_rot, world_pos = [rotations[:, 0]], [positions[:, 0]]
    for bone, parent in enumerate(parents, start=1):
        above = parent + 1  # row of the parent; 0 is the root
        world_pos.append(world_pos[above] + quat_apply(world_rot[above], positions[:, bone]))
        world_rot.append(quat_mul(world_rot[above], rotations[:, bone]))
    return np.stack(world_pos[1:], axis=1)


@dataclass
class _VmcPending:
    """The messages of the VMC frame being received."""

    root: tuple | None = None
    bones: dict[str, tuple] = field(default_factory=dict)
    datagrams: int = 0
    size: int = 0
    largest: int = 0


class VmcAssembler:
    """Collects /VMC/Ext/... bundles into frames that end at /VMC/Ext/T (index = round(T × fps))."""

    transport = "VMC"

    def __init__(self, selection: JointSelection | None = None, fps: float = 30.0) -> None:
        if not (math.isfinite(fps) and fps > 0):
            raise GesturecastError(f"--fps must be a positive number, got {fps}")
        self.selection = selection
        self.fps = fps
        self.names: tuple[str, ...] = ()
        self.style = ""
        self.undecodable = 0
        self.foreign = 0
        self._pending = _VmcPending()
        self._last_index = -1
        self._plan: tuple[tuple[str, ...], tuple[int, ...]] = ((), ())
        self._selected_rows: list[int] = []

    def feed(self, payload: bytes | str, arrival: float) -> list[FrameArrival]:
        """Decode one datagram (usually a bundle); return the frames it ended."""
        try:
            messages = list(iter_messages(decode_packet(bytes(payload))))
        except OscDecodeError:
            self.undecodable += 1
            return []
        done: list[FrameArrival] = []
        if self._starts_new_frame(messages):
            done.append(self._finish(math.nan, arrival, complete=False))
        pending = self._pending
        pending.datagrams, pending.size = pending.datagrams + 1, pending.size + len(payload)
        pending.largest = max(pending.largest, len(payload))
        for message in messages:
            if message.address == VMC_BONE and message.typetags == "s" + "f" * 7:
                self._pending.bones[str(message.args[0])] = message.args[1:8]
            elif message.address == VMC_ROOT and message.typetags.startswith("s" + "f" * 7):
                self._pending.root = message.args[1:8]
            elif message.address == VMC_TIME and message.typetags == "f":
                done.append(self._finish(float(message.args[0]), arrival, complete=True))
            elif not message.address.startswith("/VMC/"):
                self.foreign += 1
        return done

    def flush(self, arrival: float) -> list[FrameArrival]:
        """The frame being received, as an incomplete frame, if it has any bones."""
        return [self._finish(math.nan, arrival, complete=False)] if self._pending.bones else []

    def plot_positions(self, samples: np.ndarray) -> np.ndarray:
        """World positions (N, K, 3) of the selected bones, by forward kinematics over the humanoid tree."""
        return vmc_world_positions(samples, self._plan[1])[:, self._selected_rows]

    def _starts_new_frame(self, messages: list[OscMessage]) -> bool:
        """True when this datagram repeats a bone of the pending frame: its /VMC/Ext/T was lost (or never sent)."""
        for message in messages:
            if message.address == VMC_BONE and message.args:
                return message.args[0] in self._pending.bones
            if message.address == VMC_ROOT:
                return self._pending.root is not None
        return False

    def _finish(self, stream_time: float, arrival: float, complete: bool) -> FrameArrival:
        """Close the pending frame and start the next."""
        pending, self._pending = self._pending, _VmcPending()
        index = round(stream_time * self.fps) if math.isfinite(stream_time) else self._last_index + 1
        self._last_index = index
        if complete and not self.names and pending.bones:
            self._learn_bones(tuple(pending.bones))
        sample = self._sample(pending) if complete else None
        return FrameArrival(index, stream_time, arrival, pending.datagrams, pending.size, pending.largest,
                            len(pending.bones), complete and bool(pending.bones), sample)

    def _learn_bones(self, names: tuple[str, ...]) -> None:
        """Remember the bones this performer sends and plan forward kinematics for the selection."""
        self.names = names
        if self.selection is None:
            return
        self.selection.resolve(names)
        self.selection.narrow(_TREE_PARENT)  # forward kinematics needs Unity's humanoid hierarchy
        self._plan = fk_plan(set(names), self.selection.names)
        self._selected_rows = [self._plan[0].index(name) for name in self.selection.names]

    def _sample(self, pending: _VmcPending) -> np.ndarray | None:
        """The root and the planned bones' rows of one frame, or None when a planned bone is missing."""
        order = self._plan[0]
        if not self._selected_rows or any(bone not in pending.bones for bone in order):
            return None
        rows = [pending.root if pending.root is not None else _IDENTITY_ROW] + [pending.bones[b] for b in order]
        return np.asarray(rows, dtype=float)


# ---------------------------------------------------------------- WebSocket


class WsAssembler:
    """Reads the JSON hello / style texts and the binary frames of gesturecast's WebSocket protocol."""

    transport = "WebSocket"

    def __init__(self, selection: JointSelection | None = None) -> None:
        self.selection = selection
        self.names: tuple[str, ...] = ()
        self.style = ""
        self.fps = math.nan
        self.undecodable = 0
        self.foreign = 0

    def feed(self, payload: bytes | str, arrival: float) -> list[FrameArrival]:
        """One WebSocket message: text updates the stream description, binary is a frame."""
        if isinstance(payload, str):
            self._text(payload)
            return []
        try:
            frame = decode_frame(payload)
        except ProtocolError:
            self.undecodable += 1
            return []
        sample = None
        if self.selection is not None and self.selection.indices:
            sample = frame.world_positions[list(self.selection.indices)].astype(float)
        return [FrameArrival(frame.index, frame.time, arrival, 1, len(payload), len(payload),
                             len(frame.local_rotations), True, sample)]

    def flush(self, arrival: float) -> list[FrameArrival]:
        """WebSocket frames are never partial."""
        return []

    def plot_positions(self, samples: np.ndarray) -> np.ndarray:
        """Samples are already the selected joints' world positions, (N, K, 3) metres."""
        return samples

    def _text(self, text: str) -> None:
        """Apply a hello (joint names, fps) or a style message; anything else is counted as foreign."""
        try:
            message = json.loads(text)
        except ValueError:
            self.undecodable += 1
            return
        kind = message.get("type") if isinstance(message, dict) else None
        if kind == "hello" and isinstance(message.get("joint_names"), list):
            self.names = tuple(str(name) for name in message["joint_names"])
            self.fps = float(message.get("fps", math.nan))
            if self.selection is not None:
                self.selection.resolve(self.names)
        elif kind == "style":
            self.style = str(message.get("name", ""))
        else:
            self.foreign += 1


# ---------------------------------------------------------------- statistics


def delays_ms(times: np.ndarray, arrivals: np.ndarray, base: float) -> np.ndarray:
    """Delay of each frame beyond the least-delayed one, ms: (arrival − stream time − base) for finite times."""
    transit = arrivals - times
    return (transit[np.isfinite(transit)] - base) * 1000.0


def jitter_ms(times: np.ndarray, arrivals: np.ndarray) -> float:
    """Mean |Δtransit| of consecutive frames, ms (NaN with fewer than two timed frames)."""
    transit = arrivals - times
    transit = transit[np.isfinite(transit)]
    return float(np.mean(np.abs(np.diff(transit))) * 1000.0) if len(transit) > 1 else math.nan


def speed_ratio(times: np.ndarray, arrivals: np.ndarray) -> float:
    """Stream seconds per wall second over these frames (1 for real time; NaN when unknown)."""
    finite = np.isfinite(times)
    if finite.sum() < 2:
        return math.nan
    wall = arrivals[finite][-1] - arrivals[finite][0]
    return float((times[finite][-1] - times[finite][0]) / wall) if wall > 0 else math.inf


@dataclass
class MonitorSummary:
    """What the monitor saw, printed on exit."""

    transport: str
    source: str
    seconds: float = 0.0
    frames: int = 0
    incomplete: int = 0
    undecodable: int = 0
    foreign: int = 0
    fps: float = math.nan  # frames per second of arrival
    stream_fps: float = math.nan  # frames per second of stream time
    first_index: int = -1
    last_index: int = -1
    missing: int = 0
    gaps: int = 0
    late: int = 0
    restarts: int = 0
    speed: float = math.nan
    delay_p50: float = math.nan
    delay_p99: float = math.nan
    delay_max: float = math.nan
    jitter: float = math.nan
    datagrams_per_frame: float = math.nan
    bytes_per_frame: float = math.nan
    largest: int = 0
    oversize: int = 0
    joints: int = 0
    names: tuple[str, ...] = ()
    style: str = ""
    notes: list[str] = field(default_factory=list)
    plot_error: str = ""  # why the requested plot could not be written

    def text(self) -> str:
        """The multi-line summary."""
        lines = [f"monitor summary: {self.transport} from {self.source}, {self.seconds:.1f} s"]
        if self.frames == 0:
            return "\n".join(lines + ["  no frames received"] + [f"  {note}" for note in self.notes])
        lines += [
            f"  frames {self.frames} (indices {self.first_index}..{self.last_index}), incomplete {self.incomplete}, "
            f"undecodable {self.undecodable}, foreign {self.foreign}",
            f"  rate {self.fps:.1f} fps received, {self.stream_fps:.1f} fps of stream time",
            f"  gaps {self.gaps} ({self.missing} frames missing), late or repeated {self.late}, "
            f"restarts {self.restarts}",
            "  " + _delay_text(self.speed, self.delay_p50, self.delay_p99, self.jitter, self.delay_max),
            f"  {_wire_word(self.transport)} {self.datagrams_per_frame:.2f} per frame, {self.bytes_per_frame:.0f} B "
            f"per frame, largest {self.largest} B"
            + ("" if self.transport == "WebSocket" else f" ({self.oversize} over {MAX_DATAGRAM} B)"),
            f"  {self.joints} {'bones' if self.transport == 'VMC' else 'joints'} per frame"
            + (f" ({', '.join(self.names[:6])}{' ...' if len(self.names) > 6 else ''})" if self.names else "")
            + (f", style {self.style}" if self.style else ""),
        ]
        return "\n".join(lines + [f"  {note}" for note in self.notes])


def _wire_word(transport: str) -> str:
    """What one unit on the wire is called for a transport."""
    return "messages" if transport == "WebSocket" else "datagrams"


def _delay_text(speed: float, p50: float, p99: float, jitter: float, worst: float = math.nan) -> str:
    """The delay part of a report line; explains itself when delays cannot be measured."""
    if math.isfinite(speed) and speed > FASTER_THAN_REALTIME:
        return f"stream time runs {speed:.1f}x faster than the clock (a --fast replay?): delay not measured"
    if not math.isfinite(p50):
        return "delay unknown (no stream time)"
    text = f"delay p50 {p50:.1f} p99 {p99:.1f}"
    text += f" max {worst:.1f} ms" if math.isfinite(worst) else " ms"
    return text + f", jitter {jitter:.1f} ms"


class MonitorStats:
    """Accumulates frames; reports a one-line window (since the previous line) and the whole-run summary."""

    def __init__(self) -> None:
        self._columns: dict[str, list[float]] = {key: [] for key in
                                                 ("index", "time", "arrival", "datagrams", "size", "largest")}
        self.incomplete = self.gaps = self.missing = self.late = self.restarts = 0
        self.joints = 0
        self._expected: int | None = None
        self._holes: set[int] = set()  # recent missing indices, which a late frame may still fill
        self._base = math.inf
        self._window = (0, 0, 0)  # frames, gaps, missing at the start of the window

    @property
    def frames(self) -> int:
        """Frames received so far (complete or not)."""
        return len(self._columns["index"])

    def add(self, frame: FrameArrival) -> None:
        """Count one frame."""
        self._count_index(frame.index)
        self.incomplete += not frame.complete
        self.joints = max(self.joints, frame.joints)
        for key, value in (("index", frame.index), ("time", frame.time), ("arrival", frame.arrival),
                           ("datagrams", frame.datagrams), ("size", frame.size), ("largest", frame.largest)):
            self._columns[key].append(value)
        if math.isfinite(frame.time):
            self._base = min(self._base, frame.arrival - frame.time)

    def _count_index(self, index: int) -> None:
        """Update the missing, gap (runs of missing frames), late and restart counters for a frame index.

        A frame that arrives after a later one fills its hole (a reordered or a pushed-out incomplete frame):
        it is no longer missing, and the gap it was in shrinks, closes or splits in two."""
        expected = self._expected
        if expected is not None and (index < expected - RESTART_BACKWARDS or (index == 0 and expected > 1)):
            self.restarts += 1
            self._holes.clear()
        elif expected is not None and index > expected:
            self.gaps += 1
            self.missing += index - expected
            self._holes.update(range(max(expected, index - RESTART_BACKWARDS), index))
        elif expected is not None and index < expected:
            if index in self._holes:
                self._holes.discard(index)
                self.missing -= 1
                self.gaps += ((index - 1) in self._holes and (index + 1) in self._holes) - (
                    (index - 1) not in self._holes and (index + 1) not in self._holes)
            else:
                self.late += 1
            return
        self._expected = index + 1
        if len(self._holes) > RESTART_BACKWARDS:
            self._holes = {hole for hole in self._holes if hole >= index - RESTART_BACKWARDS}

    def _arrays(self, start: int = 0) -> dict[str, np.ndarray]:
        """The recorded columns from frame `start` on, as float arrays."""
        return {key: np.asarray(values[start:], dtype=float) for key, values in self._columns.items()}

    def window_line(self, elapsed: float, interval: float, transport: str) -> str:
        """One status line about the frames since the previous call (covering `interval` wall seconds)."""
        start, gaps, missing = self._window
        self._window = (self.frames, self.gaps, self.missing)
        head = f"[{elapsed:6.1f} s] {transport:<9}"
        if self.frames == start:
            return f"{head} no frames"
        columns = self._arrays(start)
        times, arrivals = columns["time"], columns["arrival"]
        delays = delays_ms(times, arrivals, self._base)
        p50, p99 = np.percentile(delays, [50, 99]) if len(delays) else (math.nan, math.nan)
        count = self.frames - start
        return (f"{head} {count / interval:5.1f} fps  frame {int(columns['index'][-1])}  "
                f"gaps {self.gaps - gaps} ({self.missing - missing} missing)  "
                f"{_delay_text(speed_ratio(times, arrivals), p50, p99, jitter_ms(times, arrivals))}  "
                f"{columns['datagrams'].mean():.1f} {_wire_word(transport)}/frame "
                f"{columns['size'].mean():.0f} B, max {int(columns['largest'].max())} B")

    def summary(self, transport: str, source: str, seconds: float) -> MonitorSummary:
        """The whole run."""
        result = MonitorSummary(transport, source, seconds=seconds, frames=self.frames, incomplete=self.incomplete,
                                missing=self.missing, gaps=self.gaps, late=self.late, restarts=self.restarts,
                                joints=self.joints)
        if self.frames == 0:
            return result
        columns = self._arrays()
        times, arrivals, indices = columns["time"], columns["arrival"], columns["index"]
        span = arrivals[-1] - arrivals[0]
        result.fps = (self.frames - 1) / span if span > 0 else math.nan
        steps = np.diff(times) / np.where(np.diff(indices) == 0, np.nan, np.diff(indices))
        steps = steps[np.isfinite(steps) & (steps > 0)]
        result.stream_fps = 1.0 / float(np.median(steps)) if len(steps) else math.nan
        result.first_index, result.last_index = int(indices[0]), int(indices[-1])
        result.speed = speed_ratio(times, arrivals)
        delays = delays_ms(times, arrivals, self._base)
        if len(delays):
            result.delay_p50, result.delay_p99 = (float(v) for v in np.percentile(delays, [50, 99]))
            result.delay_max = float(delays.max())
        result.jitter = jitter_ms(times, arrivals)
        result.datagrams_per_frame = float(columns["datagrams"].mean())
        result.bytes_per_frame = float(columns["size"].mean())
        result.largest = int(columns["largest"].max())
        result.oversize = int((columns["largest"] > MAX_DATAGRAM).sum())
        return result


# ---------------------------------------------------------------- receivers


class UdpReceiver:
    """A bound UDP socket whose datagrams a thread stamps (monotonic) and queues, so decoding never delays them."""

    def __init__(self, host: str, port: int) -> None:
        try:
            family, _, _, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
        except (socket.gaierror, UnicodeError) as exc:
            raise GesturecastError(f"cannot resolve host {host!r}: {exc}") from exc
        self._socket = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self._socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
            self._socket.bind(address)
        except OSError as exc:
            self._socket.close()
            raise GesturecastError(f"cannot listen on udp://{host}:{port}: {exc.strerror or exc}") from None
        self._socket.settimeout(0.1)
        self.host, self.port = host, self._socket.getsockname()[1]
        self.last_error = ""
        self._queue: collections.deque[tuple[bytes, float]] = collections.deque()
        self._ready = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, name="gesturecast-monitor-udp", daemon=True)
        self._thread.start()

    @property
    def address(self) -> str:
        """Where it listens, as a URL-like string."""
        return f"udp://{self.host}:{self.port}"

    def _read(self) -> None:
        """Thread: receive, stamp and queue datagrams until closed."""
        while not self._stop.is_set():
            try:
                data = self._socket.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            self._queue.append((data, time.monotonic()))
            self._ready.set()

    def receive(self, timeout: float) -> list[tuple[bytes | str, float]]:
        """Everything received so far, waiting up to `timeout` seconds for the first datagram."""
        if not self._queue:
            self._ready.wait(timeout)
        self._ready.clear()
        items = []
        while self._queue:
            items.append(self._queue.popleft())
        return items

    def close(self) -> None:
        """Stop the thread and close the socket."""
        self._stop.set()
        self._thread.join()
        self._socket.close()


def websocket_url(text: str) -> str:
    """A ws:// or wss:// URL from "ws://HOST:PORT/PATH", "HOST:PORT", "HOST" or "PORT" (default 127.0.0.1:8765)."""
    from websockets.exceptions import InvalidURI
    from websockets.uri import parse_uri

    value = text.strip()
    if "://" not in value:
        host, port = parse_hostport(value, "127.0.0.1", DEFAULT_PORTS["ws"])
        value = f"ws://{f'[{host}]' if ':' in host else host}:{port}/"
    try:
        parse_uri(value)
    except InvalidURI as exc:
        raise GesturecastError(f"{text!r} is not a WebSocket URL (ws://HOST:PORT/): {exc}") from None
    return value


class WsReceiver:
    """A WebSocket client that (re)connects until told to stop; messages are stamped when they are read."""

    def __init__(self, url: str) -> None:
        self.url = websocket_url(url)
        self.address = self.url
        self.connects = 0
        self.last_error = ""
        self._connection = None
        self._stack = contextlib.ExitStack()  # exits the connection's context when closed

    def receive(self, timeout: float) -> list[tuple[bytes | str, float]]:
        """Messages available now, waiting up to `timeout` seconds (connecting first when needed and timeout > 0)."""
        from websockets.exceptions import ConnectionClosed

        if self._connection is None and (timeout <= 0 or not self._connect(timeout)):
            return []
        items: list[tuple[bytes | str, float]] = []
        try:
            while len(items) < BATCH:
                message = self._connection.recv(timeout=0 if items else timeout)
                items.append((message, time.monotonic()))
        except TimeoutError:
            pass
        except ConnectionClosed:
            self.close()
            self.last_error = "the server closed the connection"
        return items

    def _connect(self, timeout: float) -> bool:
        """Try to connect once; on failure note why and wait out `timeout`."""
        from websockets.exceptions import InvalidHandshake
        from websockets.sync.client import connect

        started = time.monotonic()
        stack = contextlib.ExitStack()
        try:
            self._connection = stack.enter_context(connect(self.url, compression=None, proxy=None,
                                                           open_timeout=max(timeout, 1.0), max_size=16 * 1024 * 1024))
        except (OSError, TimeoutError, InvalidHandshake) as exc:
            self.last_error = f"cannot connect to {self.url}: {exc}"
            time.sleep(max(0.0, timeout - (time.monotonic() - started)))
            return False
        self._stack, self.connects, self.last_error = stack, self.connects + 1, ""
        return True

    def close(self) -> None:
        """Close the connection, if any."""
        self._stack.close()
        self._connection = None


class Receiver(Protocol):
    """A source of (payload, arrival time) pairs."""

    address: str
    last_error: str

    def receive(self, timeout: float) -> list[tuple[bytes | str, float]]: ...

    def close(self) -> None: ...


# ---------------------------------------------------------------- the monitor


@dataclass
class MonitorOptions:
    """What `gesturecast monitor` was asked to do."""

    transport: str  # "osc", "vmc" or "ws"
    address: str = ""  # [HOST:]PORT for osc/vmc, a URL or [HOST:]PORT for ws; "" for the default
    duration: float | None = None  # wall seconds; None: until stopped
    idle: float | None = None  # stop after this many seconds without data (once data arrived)
    plot: str | None = None
    joints: tuple[str, ...] = DEFAULT_JOINTS
    fps: float = 30.0  # VMC: frame rate for turning /VMC/Ext/T into indices


def check_options(options: MonitorOptions) -> None:
    """Raise GesturecastError for options that cannot work, before anything is opened."""
    if options.transport not in TRANSPORTS:
        raise GesturecastError(f"transport must be one of {', '.join(TRANSPORTS)}, got {options.transport!r}")
    for name in ("duration", "idle"):
        value = getattr(options, name)
        if value is not None and not (math.isfinite(value) and value > 0):
            raise GesturecastError(f"--{name} must be a positive number of seconds, got {value}")
    if options.plot is not None:
        path = Path(options.plot)
        if path.suffix.lower() != ".png":
            raise InputFileError(path, "the plot is written as PNG: give a file name ending in .png")
        if not path.parent.is_dir():
            raise InputFileError(path, f"cannot write the plot: folder {path.parent} does not exist")
        if not [name for name in options.joints if name.strip()]:
            raise GesturecastError("--joints: name at least one joint to plot")


class Monitor:
    """Receives one stream, prints a line a second and a summary, and optionally writes the plot."""

    def __init__(self, options: MonitorOptions) -> None:
        check_options(options)
        self.options = options
        self.selection = JointSelection([n.strip() for n in options.joints if n.strip()]) if options.plot else None
        if options.transport == "osc":
            self.assembler: Assembler = OscAssembler(self.selection)
        elif options.transport == "vmc":
            self.assembler = VmcAssembler(self.selection, options.fps)
        else:
            self.assembler = WsAssembler(self.selection)
        self.receiver: Receiver = self._open_receiver(options)
        self.stats = MonitorStats()
        self._samples: collections.deque[tuple[float, np.ndarray]] = collections.deque(maxlen=PLOT_FRAMES)

    @staticmethod
    def _open_receiver(options: MonitorOptions) -> Receiver:
        """The UDP socket or WebSocket client for the options' transport."""
        if options.transport == "ws":
            return WsReceiver(options.address)
        host, port = parse_hostport(options.address, "127.0.0.1", DEFAULT_PORTS[options.transport])
        return UdpReceiver(host, port)

    def _take(self, frames: list[FrameArrival], first_arrival: float) -> None:
        """Count frames and keep their plot samples (x = stream time, else arrival time)."""
        for frame in frames:
            self.stats.add(frame)
            if frame.sample is not None:
                x = frame.time if math.isfinite(frame.time) else frame.arrival - first_arrival
                self._samples.append((x, frame.sample))

    def run(self, out: TextIO, stop: threading.Event | None = None) -> MonitorSummary:
        """Monitor until `duration`, `idle` or `stop`; print status lines to `out`; return the summary."""
        stop = stop or threading.Event()
        options = self.options
        started = time.monotonic()
        last_data, last_line, last_error, noted = math.nan, started, "", False
        try:
            while not stop.is_set():
                now = time.monotonic()
                if options.duration is not None and now - started >= options.duration:
                    break
                if options.idle is not None and now - last_data >= options.idle:
                    break
                for payload, arrival in self.receiver.receive(timeout=0.1):
                    last_data = arrival
                    self._take(self.assembler.feed(payload, arrival), started)
                if self.receiver.last_error != last_error:
                    last_error = self.receiver.last_error
                    if last_error:
                        print(f"monitor: {last_error}", file=out, flush=True)
                if self.selection is not None and self.selection.resolved and not noted:
                    noted = True
                    if self.selection.note():
                        print(f"monitor: {self.selection.note()}", file=out, flush=True)
                now = time.monotonic()
                if now - last_line >= 1.0:
                    print(self.stats.window_line(now - started, now - last_line, self.assembler.transport),
                          file=out, flush=True)
                    last_line = now
            for payload, arrival in self.receiver.receive(timeout=0.0):  # what arrived while stopping
                self._take(self.assembler.feed(payload, arrival), started)
        finally:
            self.receiver.close()
        self._take(self.assembler.flush(time.monotonic()), started)
        summary = self._summary(time.monotonic() - started)
        if options.plot is not None:
            try:
                summary.notes.append(self._write_plot(Path(options.plot)))
            except GesturecastError as exc:
                summary.plot_error = str(exc)
        return summary

    def _summary(self, seconds: float) -> MonitorSummary:
        """The stats' summary with the assembler's counters and names."""
        summary = self.stats.summary(self.assembler.transport, self.receiver.address, seconds)
        summary.undecodable, summary.foreign = self.assembler.undecodable, self.assembler.foreign
        summary.names, summary.style = self.assembler.names, self.assembler.style
        return summary

    def _write_plot(self, path: Path) -> str:
        """Write the PNG of the selected joints; return a line saying so, or raise GesturecastError saying why not."""
        if self.selection is None or not self.selection.names:
            wanted = ", ".join(self.selection.requested) if self.selection else ""
            note = self.selection.note() if self.selection is not None else ""
            raise GesturecastError(f"no plot written: none of the joints {wanted} arrived"
                                   + (f" ({note})" if note else ""))
        if not self._samples:
            raise GesturecastError(f"no plot written: no complete frame carried {', '.join(self.selection.names)}")
        times = np.array([x for x, _ in self._samples])
        positions = self.assembler.plot_positions(np.stack([sample for _, sample in self._samples]))
        title = f"{self.assembler.transport} {self.receiver.address}: world positions (m) over stream time (s)"
        image = plot_image(times, positions, self.selection.names, title)
        try:
            with atomic_write(path, "wb") as handle:
                handle.write(encode_png(image))
        except OSError as exc:
            raise InputFileError(path, f"cannot write the plot: {exc.strerror or exc}") from None
        return f"plot of {', '.join(self.selection.names)} ({len(times)} frames) written to {path}"


# ---------------------------------------------------------------- PNG plot

PLOT_WIDTH = 960
PLOT_LEFT = 64  # room for value labels
PLOT_RIGHT = 16
STRIP_HEIGHT = 56
JOINT_GAP = 18  # the joint name's row above its three strips
BACKGROUND = (255, 255, 255)
INK = (40, 40, 40)
GRID = (225, 225, 225)
AXIS_COLORS = ((200, 40, 40), (30, 140, 30), (40, 80, 210))  # x, y, z

# A 5x7 bitmap font: each glyph is 7 rows, each row a byte whose low 5 bits are the pixels (hex).
_FONT = {
    " ": "00000000000000", "?": "0E110102040004", ".": "00000000000C0C", ",": "000000000C0408", "-": "0000001F000000",
    "+": "0004041F040400", ":": "000C0C000C0C00", "_": "0000000000001F", "/": "00010204081000", "(": "02040808080402",
    ")": "08040202020408", "=": "00001F001F0000", "%": "18190204081303", "0": "0E11131519110E", "1": "040C040404040E",
    "2": "0E11010204081F", "3": "1F02040201110E", "4": "02060A121F0202", "5": "1F101E0101110E", "6": "0608101E11110E",
    "7": "1F010204080808", "8": "0E11110E11110E", "9": "0E11110F01020C", "A": "0E1111111F1111", "B": "1E11111E11111E",
    "C": "0E11101010110E", "D": "1C12111111121C", "E": "1F10101E10101F", "F": "1F10101E101010", "G": "0E11101711110F",
    "H": "1111111F111111", "I": "0E04040404040E", "J": "0702020202120C", "K": "11121418141211", "L": "1010101010101F",
    "M": "111B1515111111", "N": "11111915131111", "O": "0E11111111110E", "P": "1E11111E101010", "Q": "0E11111115120D",
    "R": "1E11111E141211", "S": "0F10100E01011E", "T": "1F040404040404", "U": "1111111111110E", "V": "11111111110A04",
    "W": "1111111515150A", "X": "11110A040A1111", "Y": "1111110A040404", "Z": "1F01020408101F", "a": "00000E010F110F",
    "b": "1010161911111E", "c": "00000E1010110E", "d": "01010D1311110F", "e": "00000E111F100E", "f": "0609081C080808",
    "g": "000F11110F010E", "h": "10101619111111", "i": "04000C0404040E", "j": "0200060202120C", "k": "10101214181412",
    "l": "0C04040404040E", "m": "00001A15151111", "n": "00001619111111", "o": "00000E1111110E", "p": "00001E111E1010",
    "q": "00000D130F0101", "r": "00001619101010", "s": "00000E100E011E", "t": "08081C08080906", "u": "0000111111130D",
    "v": "00001111110A04", "w": "0000111115150A", "x": "0000110A040A11", "y": "000011110F010E", "z": "00001F0204081F",
}


@lru_cache(maxsize=128)
def glyph(char: str) -> np.ndarray:
    """The (7, 5) boolean bitmap of one character (unknown characters draw as '?')."""
    rows = np.frombuffer(bytes.fromhex(_FONT.get(char, _FONT["?"])), dtype=np.uint8)
    return np.unpackbits(rows[:, None], axis=1)[:, 3:].astype(bool)


def draw_text(canvas: np.ndarray, x: int, y: int, text: str, color: tuple[int, int, int], scale: int = 1) -> None:
    """Draw `text` with its top-left corner at (x, y), 6·scale pixels per character; clipped to the canvas."""
    height, width = canvas.shape[:2]
    for position, char in enumerate(text):
        bitmap = np.kron(glyph(char), np.ones((scale, scale), dtype=bool))
        left = x + position * 6 * scale
        ys, xs = np.nonzero(bitmap)
        ys, xs = ys + y, xs + left
        keep = (ys >= 0) & (ys < height) & (xs >= 0) & (xs < width)
        canvas[ys[keep], xs[keep]] = color


def draw_polyline(canvas: np.ndarray, xs: np.ndarray, ys: np.ndarray, color: tuple[int, int, int]) -> None:
    """Draw connected line segments through the points (pixel coordinates), two pixels thick, clipped."""
    xs, ys = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
    if len(xs) == 1:
        xs, ys = np.repeat(xs, 2), np.repeat(ys, 2)
    dx, dy = np.diff(xs), np.diff(ys)
    counts = np.ceil(np.maximum(np.abs(dx), np.abs(dy))).astype(int) + 1
    segment = np.repeat(np.arange(len(dx)), counts)
    step = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    t = step / np.maximum(counts - 1, 1)[segment]
    px = np.rint(xs[segment] + t * dx[segment]).astype(int)
    py = np.rint(ys[segment] + t * dy[segment]).astype(int)
    height, width = canvas.shape[:2]
    for ox, oy in ((0, 0), (0, 1)):
        qx, qy = px + ox, py + oy
        keep = (qx >= 0) & (qx < width) & (qy >= 0) & (qy < height)
        canvas[qy[keep], qx[keep]] = color


def nice_step(span: float, most: int = 10) -> float:
    """The smallest of 1, 2, 5 × 10^k giving at most `most` ticks over `span`."""
    if not span > 0:
        return 1.0
    raw = span / most
    power = 10.0 ** math.floor(math.log10(raw))
    return next(m * power for m in (1, 2, 5, 10) if m * power >= raw)


def _rectangle(canvas: np.ndarray, top: int, left: int, bottom: int, right: int, color: tuple[int, int, int]) -> None:
    """Draw a one-pixel rectangle outline (inclusive corners)."""
    canvas[top, left : right + 1] = color
    canvas[bottom, left : right + 1] = color
    canvas[top : bottom + 1, left] = color
    canvas[top : bottom + 1, right] = color


def plot_image(times: np.ndarray, positions: np.ndarray, names: Sequence[str], title: str) -> np.ndarray:
    """An RGB image (H, W, 3) uint8: per joint three strips (x red, y green, z blue) over time, each scaled
    to its own range (printed at its left), sharing one time axis with ticks in seconds."""
    times = np.asarray(times, dtype=float)
    t0, t1 = float(times.min()), float(times.max())
    t_span = t1 - t0 if t1 > t0 else 1.0
    top = 28
    block = JOINT_GAP + 3 * STRIP_HEIGHT
    height = top + len(names) * block + 28
    canvas = np.full((height, PLOT_WIDTH, 3), BACKGROUND, dtype=np.uint8)
    right = PLOT_WIDTH - PLOT_RIGHT
    draw_text(canvas, 8, 8, title, INK)
    step = nice_step(t_span)
    ticks = np.arange(math.ceil(t0 / step) * step, t1 + step * 1e-6, step)
    tick_x = np.rint(PLOT_LEFT + (ticks - t0) / t_span * (right - PLOT_LEFT)).astype(int)
    x = PLOT_LEFT + (times - t0) / t_span * (right - PLOT_LEFT)
    for joint, name in enumerate(names):
        y0 = top + joint * block
        draw_text(canvas, PLOT_LEFT, y0 + 6, name, INK)
        for axis in range(3):
            s0 = y0 + JOINT_GAP + axis * STRIP_HEIGHT
            s1 = s0 + STRIP_HEIGHT - 4
            values = positions[:, joint, axis]
            low, high = float(values.min()), float(values.max())
            middle, half = (low + high) / 2, max(high - low, 1e-3) / 2
            canvas[s0 + 1 : s1, tick_x.clip(PLOT_LEFT, right)] = GRID
            _rectangle(canvas, s0, PLOT_LEFT, s1, right, INK)
            y = s1 - 3 - (values - (middle - half)) / (2 * half) * (s1 - s0 - 6)
            draw_polyline(canvas, x, y, AXIS_COLORS[axis])
            decimals = max(3, 1 - math.floor(math.log10(2 * half)))
            draw_text(canvas, 4, s0 + 1, f"{middle + half:.{decimals}f}", INK)
            draw_text(canvas, 4, s1 - 7, f"{middle - half:.{decimals}f}", INK)
            draw_text(canvas, PLOT_LEFT - 10, (s0 + s1) // 2 - 3, "xyz"[axis], AXIS_COLORS[axis])
    axis_y = top + len(names) * block + 4
    for tick, position in zip(ticks, tick_x):
        canvas[axis_y - 4 : axis_y, position] = INK
        label = f"{tick:.6g}"
        draw_text(canvas, position - 3 * len(label), axis_y + 2, label, INK)
    draw_text(canvas, right - 5, axis_y + 12, "s", INK)
    return canvas
