"""Publishing to a WebSocketServer at a steady frame rate, each frame stamped with its send time, and reading what a
client receives for a while."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Iterator
from typing import Any

from gesturecast.stream.wire.frame import Frame
from gesturecast.stream.wire.ws_server import WebSocketServer


def publish_paced(
    server: WebSocketServer, frames: Iterator[Frame], fps: float = 30.0, published_at: list[float] | None = None
) -> int:
    """Publish at `fps` to absolute deadlines, stamping each frame with perf_counter() to measure delay; returns
    how many frames were published. `published_at`, when given, gets each frame's stamp."""
    start, count = time.perf_counter(), 0
    for count, frame in enumerate(frames, 1):
        time.sleep(max(0.0, start + (count - 1) / fps - time.perf_counter()))
        frame.time = time.perf_counter()
        server.publish(frame)
        if published_at is not None:
            published_at.append(frame.time)
    return count


async def read_for(client: Any, watch_s: float) -> tuple[list[dict], list[float]]:
    """What a websockets client receives over `watch_s` seconds (or until 1 s passes with nothing): its text
    messages as JSON, and the perf_counter() arrival time of each binary frame."""
    texts: list[dict] = []
    arrivals: list[float] = []
    end = time.monotonic() + watch_s
    while time.monotonic() < end:
        try:
            message = await asyncio.wait_for(client.recv(), timeout=1.0)
        except TimeoutError:
            break
        if isinstance(message, bytes):
            arrivals.append(time.perf_counter())
        else:
            texts.append(json.loads(message))
    return texts, arrivals
