"""Publishing to a WebSocketServer at a steady frame rate, each frame stamped with its send time."""

from __future__ import annotations

import time
from collections.abc import Iterator

from gesturecast.stream.wire.frame import Frame
from gesturecast.stream.wire.ws_server import WebSocketServer


def publish_paced(server: WebSocketServer, frames: Iterator[Frame], fps: float = 30.0) -> int:
    """Publish at `fps` to absolute deadlines, stamping each frame with perf_counter() to measure delay; returns
    how many frames were published."""
    start, count = time.perf_counter(), 0
    for count, frame in enumerate(frames, 1):
        time.sleep(max(0.0, start + (count - 1) / fps - time.perf_counter()))
        frame.time = time.perf_counter()
        server.publish(frame)
    return count
