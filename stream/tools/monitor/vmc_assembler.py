"""VMC frames from /VMC/Ext/... bundles: a frame ends at /VMC/Ext/T (index = round(T × fps)), and the plot's
world positions come from the bones' Unity local poses by forward kinematics over Unity's humanoid hierarchy."""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.core.humanoid_bones import HUMANOID_TREE, TREE_PARENT
from gesturecast.model.geometry.skeleton import forward_kinematics
from gesturecast.stream.tools.monitor.face import FaceReading
from gesturecast.stream.tools.monitor.frames import FrameArrival, JointSelection
from gesturecast.stream.wire.osc_codec import OscDecodeError, OscMessage, decode_packet, iter_messages
from gesturecast.stream.wire.unity import from_unity_positions, from_unity_quaternions
from gesturecast.stream.wire.vmc_publisher import BLEND_ADDRESS as VMC_BLEND
from gesturecast.stream.wire.vmc_publisher import BONE_ADDRESS as VMC_BONE
from gesturecast.stream.wire.vmc_publisher import ROOT_ADDRESS as VMC_ROOT
from gesturecast.stream.wire.vmc_publisher import TIME_ADDRESS as VMC_TIME

_TREE_ORDER = {bone: order for order, (bone, _) in enumerate(HUMANOID_TREE)}
_IDENTITY_ROW = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)  # Unity position xyz, quaternion xyzw


def fk_plan(present: Collection[str], selected: Sequence[str]) -> tuple[tuple[str, ...], tuple[int, ...]]:
    """The humanoid bones forward kinematics must visit to place `selected` (the present ones among them and
    their ancestors, parents first) and each one's parent's position in that list (-1: the VMC root)."""
    needed: set[str] = set()
    for bone in selected:
        current: str | None = bone if bone in TREE_PARENT else None
        while current is not None:
            if current in present:
                needed.add(current)
            current = TREE_PARENT[current]
    order = tuple(sorted(needed, key=_TREE_ORDER.__getitem__))
    parents = []
    for bone in order:
        parent = TREE_PARENT[bone]
        while parent is not None and parent not in needed:
            parent = TREE_PARENT[parent]
        parents.append(-1 if parent is None else order.index(parent))
    return order, tuple(parents)


def vmc_world_positions(rows: np.ndarray, parents: Sequence[int]) -> np.ndarray:
    """World positions (N, B, 3), right-handed metres, of B bones from VMC rows (N, 1 + B, 7): row 0 the root,
    then each bone's Unity local position xyz and rotation xyzw; `parents` index the bones (-1: the root)."""
    positions, rotations = from_unity_positions(rows[..., :3]), from_unity_quaternions(rows[..., 3:])
    _, world = forward_kinematics(rotations, positions, (-1, *(parent + 1 for parent in parents)))
    return world[..., 1:, :]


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
        self.face = FaceReading()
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
            elif message.address == VMC_BLEND and message.typetags == "sf":
                self.face.set(str(message.args[0]), float(message.args[1]))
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
        return FrameArrival(
            index,
            stream_time,
            arrival,
            pending.datagrams,
            pending.size,
            pending.largest,
            len(pending.bones),
            complete and bool(pending.bones),
            sample,
        )

    def _learn_bones(self, names: tuple[str, ...]) -> None:
        """Remember the bones this performer sends and plan forward kinematics for the selection."""
        self.names = names
        if self.selection is None:
            return
        self.selection.resolve(names)
        self.selection.narrow(TREE_PARENT)  # forward kinematics needs Unity's humanoid hierarchy
        self._plan = fk_plan(set(names), self.selection.names)
        self._selected_rows = [self._plan[0].index(name) for name in self.selection.names]

    def _sample(self, pending: _VmcPending) -> np.ndarray | None:
        """The root and the planned bones' rows of one frame, or None when a planned bone is missing."""
        order = self._plan[0]
        if not self._selected_rows or any(bone not in pending.bones for bone in order):
            return None
        rows = [pending.root if pending.root is not None else _IDENTITY_ROW] + [pending.bones[b] for b in order]
        return np.asarray(rows, dtype=float)
