"""Raw OSC over UDP: each pose as datagrams of <= 1400 bytes under /gesturecast/... (docs/osc-address-space.md).

Every datagram is one message whose first two arguments are the frame index (`i`) and timestamp (`f`), so a
receiver can reassemble a frame from its chunks and notice a lost one. Sending never raises into the frame loop:
errors (receiver down: ECONNREFUSED, full socket buffer) are counted in `stats`, and a receiver that refuses
datagrams is reported in one line when it starts and again every REFUSED_REPORT_S while it lasts.
"""

from __future__ import annotations

import errno
import socket
import struct
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.stream.wire.frame import Frame, StreamInfo
from gesturecast.stream.wire.osc_codec import (
    encode_fixed_message,
    encode_message,
    message_size,
    osc_string,
    padded_size,
)

MAX_DATAGRAM = 1400  # larger datagrams fragment on Ethernet; a lost fragment loses the whole datagram
REFUSED_REPORT_S = 10.0  # while a receiver refuses datagrams, one line at the start and one this often after
FRAME_ADDRESS = "/gesturecast/frame"
ROOT_ADDRESS = "/gesturecast/root"
ROTATIONS_ADDRESS = "/gesturecast/joints/rot"
POSITIONS_ADDRESS = "/gesturecast/joints/pos"
SKELETON_ADDRESS = "/gesturecast/skeleton"
FACE_ADDRESS = "/gesturecast/face"
FINGERS_ADDRESS = "/gesturecast/fingers"
FINGER_SKELETON_ADDRESS = "/gesturecast/skeleton/fingers"
_INDEX_TIME = struct.Struct(">if")  # the first two arguments of every message


@dataclass
class SendStats:
    """Counters of one UDP publisher; `send_errors` counts datagrams the OS refused (they are dropped)."""

    frames: int = 0
    datagrams: int = 0
    bytes: int = 0
    send_errors: int = 0
    last_error: str = ""


def _stderr_line(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


class UdpSender:
    """One non-blocking, connected UDP socket whose send errors are counted, never raised.

    `label` names the stream in the refusal notices (e.g. "OSC"); `report` receives each notice line.
    """

    def __init__(self, host: str, port: int, label: str = "UDP", report: Callable[[str], None] = _stderr_line) -> None:
        family, address = _resolve(host, port)
        self.stats = SendStats()
        self._target, self._report = f"{label} receiver {host}:{port}", report
        self._refused, self._reported_at = 0, -float("inf")
        self._socket = socket.socket(family, socket.SOCK_DGRAM)
        try:
            if family == socket.AF_INET:
                self._socket.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
            self._socket.setblocking(False)
            self._socket.connect(address)  # connected: the kernel reports ECONNREFUSED from ICMP
        except OSError as exc:
            self._socket.close()
            raise GesturecastError(f"cannot send to {host}:{port}: {exc.strerror or exc}") from exc

    def send(self, datagram: bytes) -> None:
        """Send one datagram; count it, or count the error and drop it."""
        try:
            self._socket.send(datagram)
        except OSError as exc:
            self.stats.send_errors += 1
            self.stats.last_error = errno.errorcode.get(exc.errno or 0, str(exc))
            if exc.errno == errno.ECONNREFUSED:
                self._note_refused()
            return
        self.stats.datagrams += 1
        self.stats.bytes += len(datagram)

    def _note_refused(self) -> None:
        """Count a refused datagram; say so when the refusals start, then every REFUSED_REPORT_S while they last."""
        self._refused += 1
        now = time.monotonic()
        if now - self._reported_at < REFUSED_REPORT_S:
            return
        if self._reported_at == -float("inf") or now - self._reported_at > 2 * REFUSED_REPORT_S:
            self._report(
                f"{self._target} refuses datagrams (ICMP port unreachable: nothing listens there); the stream goes on"
            )
        else:
            self._report(
                f"{self._target} still refuses datagrams: {self._refused} in the last {now - self._reported_at:.0f} s"
            )
        self._refused, self._reported_at = 0, now

    def close(self) -> None:
        """Close the socket (idempotent)."""
        self._socket.close()


def _resolve(host: str, port: int) -> tuple[socket.AddressFamily, tuple]:
    """Return (address family, socket address) for a UDP destination, or raise GesturecastError."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as exc:
        raise GesturecastError(f"cannot resolve host {host!r}: {exc}") from exc
    family, _, _, _, address = infos[0]
    return family, address


@lru_cache(maxsize=64)
def items_per_chunk(address: str, prefix_tags: str, floats_per_item: int, limit: int = MAX_DATAGRAM) -> int:
    """The most items (of `floats_per_item` floats each) that fit one message after `prefix_tags` under `limit`."""
    count = 0
    while message_size(address, prefix_tags + "f" * floats_per_item * (count + 1)) <= limit:
        count += 1
    if count == 0:
        raise ValueError(f"{limit} bytes cannot hold one item of {address}")
    return count


class FaceMessage:
    """The /gesturecast/face message (`i f` then `s f` per face channel: name, value) as a template whose index,
    time and values are overwritten per frame, so the names are encoded once."""

    def __init__(self, names: tuple[str, ...]) -> None:
        pairs = [item for name in names for item in (name, 0.0)]
        self._buffer = bytearray(encode_message(FACE_ADDRESS, 0, 0.0, *pairs))
        self._view = np.frombuffer(self._buffer, dtype=np.uint8)
        self._stamp = len(osc_string(FACE_ADDRESS)) + len(osc_string(",if" + "sf" * len(names)))
        offset, slots = self._stamp + 8, []
        for name in names:
            offset += len(osc_string(name))
            slots.append(np.arange(offset, offset + 4))
            offset += 4
        self._slots = np.array(slots, dtype=np.intp).reshape(len(names), 4)

    def encode(self, index: int, time: float, values: np.ndarray) -> bytes:
        """The message of one frame (values clipped to [0, 1], float32)."""
        _INDEX_TIME.pack_into(self._buffer, self._stamp, index, time)
        self._view[self._slots] = np.clip(values, 0.0, 1.0).astype(">f4").view(np.uint8).reshape(-1, 4)
        return bytes(self._buffer)


def frame_datagrams(
    frame: Frame, limit: int = MAX_DATAGRAM, face: FaceMessage | None = None, fingers: bool = False
) -> list[bytes]:
    """Encode one frame: header, root, then joint rotation and position chunks, each <= `limit` bytes, then the
    face when `face` (the stream's face message) is given, then the finger rotation chunks with `fingers`."""
    index, time = int(frame.index), float(frame.time)
    datagrams = [
        encode_message(FRAME_ADDRESS, index, time, len(frame.local_rotations), float(frame.audio_level), frame.style),
        encode_fixed_message(ROOT_ADDRESS, "if", (index, time), frame.root_position, frame.root_rotation),
    ]
    for address, values, width in (
        (ROTATIONS_ADDRESS, frame.local_rotations, 4),
        (POSITIONS_ADDRESS, frame.world_positions, 3),
    ):
        per_chunk = items_per_chunk(address, "ifi", width, limit)
        for start in range(0, len(values), per_chunk):
            chunk = values[start : start + per_chunk]
            datagrams.append(encode_fixed_message(address, "ifi", (index, time, start), chunk))
    if face is not None:
        datagrams.append(face.encode(index, time, frame.face))
    if fingers:
        per_chunk = items_per_chunk(FINGERS_ADDRESS, "ifi", 4, limit)
        for start in range(0, len(frame.finger_rotations), per_chunk):
            chunk = frame.finger_rotations[start : start + per_chunk]
            datagrams.append(encode_fixed_message(FINGERS_ADDRESS, "ifi", (index, time, start), chunk))
    return datagrams


def skeleton_message_size(names: tuple[str, ...]) -> int:
    """Size of a /gesturecast/skeleton message (`i f i i` then `s i` per joint) carrying `names`."""
    pairs = sum(len(osc_string(name)) + 4 for name in names)
    return len(osc_string(SKELETON_ADDRESS)) + padded_size(6 + 2 * len(names)) + 16 + pairs


def skeleton_chunks(info: StreamInfo, limit: int = MAX_DATAGRAM) -> list[range]:
    """Split the joints into consecutive ranges whose skeleton messages each fit in `limit` bytes."""
    chunks: list[range] = []
    start = 0
    while start < info.joint_count:
        stop = start
        while stop < info.joint_count and skeleton_message_size(info.joint_names[start : stop + 1]) <= limit:
            stop += 1
        if stop == start:
            raise GesturecastError(f"joint name {info.joint_names[start]!r} is too long for one OSC datagram")
        chunks.append(range(start, stop))
        start = stop
    return chunks


def skeleton_datagrams(info: StreamInfo, chunks: list[range], index: int, time: float) -> list[bytes]:
    """Encode the joint names and parents, one /gesturecast/skeleton message per chunk."""
    datagrams = []
    for chunk in chunks:
        pairs: list[str | int] = []
        for joint in chunk:
            pairs += [info.joint_names[joint], info.parents[joint]]
        datagrams.append(
            encode_message(SKELETON_ADDRESS, int(index), float(time), info.joint_count, chunk.start, *pairs)
        )
    return datagrams


def finger_skeleton_datagrams(info: StreamInfo, index: int, time: float, limit: int = MAX_DATAGRAM) -> list[bytes]:
    """The finger bones' names, as /gesturecast/skeleton/fingers messages (`i f i i` then `s` per bone: finger
    count N, first bone k, names of bones k..), each <= `limit` bytes; none without fingers."""
    names, datagrams, start = info.fingers, [], 0
    while start < len(names):
        stop = start + 1
        message = encode_message(FINGER_SKELETON_ADDRESS, int(index), float(time), len(names), start, names[start])
        while stop < len(names):
            longer = encode_message(
                FINGER_SKELETON_ADDRESS, int(index), float(time), len(names), start, *names[start : stop + 1]
            )
            if len(longer) > limit:
                break
            message, stop = longer, stop + 1
        if len(message) > limit:
            raise GesturecastError(f"finger bone name {names[start]!r} is too long for one OSC datagram")
        datagrams.append(message)
        start = stop
    return datagrams


def _arguments_at(message: bytes) -> int:
    """Where the arguments of an encoded message start: after its address and type tag strings."""
    address = len(osc_string(message[: message.index(b"\0")].decode()))
    tags = message[address : message.index(b"\0", address)].decode()
    return address + len(osc_string(tags))


class OscPublisher:
    """Publishes frames as raw OSC (see docs/osc-address-space.md) to one UDP destination."""

    def __init__(
        self,
        host: str,
        port: int,
        info: StreamInfo | None = None,
        skeleton_every: int = 30,
        max_datagram: int = MAX_DATAGRAM,
    ) -> None:
        chunks = skeleton_chunks(info, max_datagram) if info is not None else []
        # the skeleton messages differ from frame to frame only in their first two arguments (index, time)
        self._skeleton = [bytearray(d) for d in skeleton_datagrams(info, chunks, 0, 0.0)] if info is not None else []
        self._stamp_at = [
            len(osc_string(SKELETON_ADDRESS)) + len(osc_string(",ifii" + "si" * len(chunk))) for chunk in chunks
        ]
        if info is not None:
            for datagram in finger_skeleton_datagrams(info, 0, 0.0, max_datagram):
                self._skeleton.append(bytearray(datagram))
                self._stamp_at.append(_arguments_at(datagram))
        self._skeleton_every = max(1, skeleton_every)
        self._limit = max_datagram
        self._face = FaceMessage(info.face) if info is not None and info.face else None
        self._fingers = info is not None and bool(info.fingers)
        self._sender = UdpSender(host, port, "OSC")

    @property
    def stats(self) -> SendStats:
        """Frames, datagrams and bytes sent, and send errors counted so far."""
        return self._sender.stats

    def datagrams(self, frame: Frame) -> list[bytes]:
        """What `publish` sends for this frame: the skeleton description (and the finger bones, on a stream with
        fingers) every `skeleton_every` frames (when `info` was given; its encoded templates stamped with the
        frame's index and time), then the frame."""
        datagrams = []
        if self._skeleton and self._sender.stats.frames % self._skeleton_every == 0:
            for template, offset in zip(self._skeleton, self._stamp_at):
                _INDEX_TIME.pack_into(template, offset, int(frame.index), float(frame.time))
                datagrams.append(bytes(template))
        return datagrams + frame_datagrams(frame, self._limit, self._face, self._fingers)

    def publish(self, frame: Frame) -> None:
        """Send one frame (see `datagrams`); send errors are counted in `stats`, never raised."""
        for datagram in self.datagrams(frame):
            self._sender.send(datagram)
        self._sender.stats.frames += 1

    def close(self) -> None:
        """Close the socket."""
        self._sender.close()
