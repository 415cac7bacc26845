"""WebSocket frames from gesturecast's WebSocket protocol (stream/wire/ws_protocol.py): the JSON hello and style
texts describe the stream, each binary message is one whole frame."""

from __future__ import annotations

import json
import math

import numpy as np

from gesturecast.stream.tools.monitor.face import FaceReading
from gesturecast.stream.tools.monitor.frames import FrameArrival, JointSelection
from gesturecast.stream.wire.ws_protocol import ProtocolError, decode_frame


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
        self.face = FaceReading()
        self._face_names: tuple[str, ...] = ()  # the hello's "face": a client that asked (?face=1) gets GCF2 frames

    def feed(self, payload: bytes | str, arrival: float) -> list[FrameArrival]:
        """One WebSocket message: text updates the stream description, binary is a frame."""
        if isinstance(payload, str):
            self._text(payload)
            return []
        try:
            frame = decode_frame(payload, len(self._face_names))
        except ProtocolError:
            self.undecodable += 1
            return []
        self.face.set_all(self._face_names, frame.face)
        sample = None
        if self.selection is not None and self.selection.indices:
            sample = frame.world_positions[list(self.selection.indices)].astype(float)
        return [
            FrameArrival(
                frame.index,
                frame.time,
                arrival,
                1,
                len(payload),
                len(payload),
                len(frame.local_rotations),
                True,
                sample,
            )
        ]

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
            face = message.get("face")
            self._face_names = tuple(str(name) for name in face) if isinstance(face, list) else ()
            if self.selection is not None:
                self.selection.resolve(self.names)
        elif kind == "style":
            self.style = str(message.get("name", ""))
        else:
            self.foreign += 1
