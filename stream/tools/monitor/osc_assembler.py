"""Raw OSC frames from /gesturecast/... datagrams (docs/osc-address-space.md): messages collected by frame
index until a frame has all its rotations and positions; a frame still short when newer ones arrive is incomplete."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gesturecast.stream.tools.monitor.face import FaceReading
from gesturecast.stream.tools.monitor.frames import RESTART_BACKWARDS, FrameArrival, JointSelection
from gesturecast.stream.wire.osc_codec import OscDecodeError, OscMessage, decode_packet, iter_messages
from gesturecast.stream.wire.osc_publisher import (
    FACE_ADDRESS,
    FINGER_SKELETON_ADDRESS,
    FINGERS_ADDRESS,
    FRAME_ADDRESS,
    POSITIONS_ADDRESS,
    ROOT_ADDRESS,
    ROTATIONS_ADDRESS,
    SKELETON_ADDRESS,
)

REORDER_WINDOW = 2  # a frame still missing chunks when a frame this much newer arrives is incomplete

_OSC_LAYOUTS = {  # address: (fixed leading type tags, repeated unit)
    FRAME_ADDRESS: ("ififs", ""),
    ROOT_ADDRESS: ("if" + "f" * 7, ""),
    ROTATIONS_ADDRESS: ("ifi", "ffff"),
    POSITIONS_ADDRESS: ("ifi", "fff"),
    SKELETON_ADDRESS: ("ifii", "si"),
}
_FINGER_LAYOUTS = {  # the procedural fingers: checked, not part of the body pose a frame is assembled from
    FINGERS_ADDRESS: ("ifi", "ffff"),
    FINGER_SKELETON_ADDRESS: ("ifii", "s"),
}


def tags_match(tags: str, prefix: str, unit: str) -> bool:
    """True when `tags` is `prefix` followed by whole repetitions of `unit` (nothing more when unit is empty)."""
    if not tags.startswith(prefix):
        return False
    rest = tags[len(prefix) :]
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
        self.face = FaceReading()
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
            if message.address == FACE_ADDRESS:  # the face: not part of the pose a frame is assembled from
                self.foreign += not self.face.read_osc(message)
                continue
            if message.address in _FINGER_LAYOUTS:
                self.foreign += not tags_match(message.typetags, *_FINGER_LAYOUTS[message.address])
                continue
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
        return FrameArrival(
            pending.index,
            pending.time,
            arrival,
            pending.datagrams,
            pending.size,
            pending.largest,
            max(pending.joints, 0),
            complete,
            sample,
        )
