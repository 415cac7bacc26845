"""What every transport's assembler produces: one received frame (FrameArrival), the joints asked for on the
command line (JointSelection) and the Assembler interface, bytes in and frames out, with no socket involved.

Raw OSC frames are reassembled from their chunks by index (complete = J rotations and J positions);
WebSocket frames are one message each; VMC frames end at /VMC/Ext/T and have no index, so the monitor
uses round(T × fps). Gaps are jumps in the index; a frame missing a chunk counts as incomplete.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from gesturecast.stream.tools.monitor.face import FaceReading

RESTART_BACKWARDS = 300  # an index this far behind the expected one means the sender restarted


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
    face: FaceReading  # the newest face values, when the stream has a face

    def feed(self, payload: bytes | str, arrival: float) -> list[FrameArrival]: ...

    def flush(self, arrival: float) -> list[FrameArrival]: ...

    def plot_positions(self, samples: np.ndarray) -> np.ndarray: ...
