"""The WebSocket server's audio input: an agent's speech (TTS chunks) sent as PCM on AUDIO_PATH.

The client connects to ws://HOST:PORT/audio with the same token as the pose stream (`?token=` or `Authorization:
Bearer`), sends a JSON text hello {"type": "audio", "format": "s16le" | "f32le", "rate": Hz, "channels": N}, is
answered {"type": "audio_ready", "buffer_seconds": S, "realtime": bool}, and then sends binary messages of
interleaved little-endian PCM, each a whole number of sample frames and at most MAX_MESSAGE bytes. One audio client
at a time; chunks may come at any pace: the stream's real-time clock plays them out, with silence while none come.
A client may run up to buffer_seconds ahead of real time; beyond that the server stops reading (TCP holds its sends
back) until the audio has played. Leaving (a normal close) ends that client's speech, not the stream.

Bad input is answered with a close code and a one-line reason: 1008 for a bad or missing hello, a path that takes no
audio, or a stream whose audio has ended; 1003 for text after the hello; 1007 for a message that is not whole frames
or holds non-finite samples; 1009 (websockets itself) for a message over MAX_MESSAGE bytes; 1013 while another audio
client is connected.
"""

from __future__ import annotations

import asyncio
import json
import logging
from typing import Protocol

import numpy as np
from websockets.asyncio.server import ServerConnection
from websockets.exceptions import ConnectionClosed
from websockets.protocol import State

from gesturecast.stream.wire.log_limit import RateLimitedLog
from gesturecast.stream.wire.pcm_format import PcmError, decode_pcm, parse_audio_hello

AUDIO_PATH = "/audio"
CLOSE_UNSUPPORTED, CLOSE_INVALID, CLOSE_POLICY, CLOSE_TRY_AGAIN = 1003, 1007, 1008, 1013
HELLO_TIMEOUT_S = 10.0
#: How often a handler held back by a full buffer looks again (s); the server's loop runs on meanwhile.
ROOM_POLL_S = 0.01
MAX_REASON_BYTES = 123  # the most a WebSocket close reason may hold

log = logging.getLogger(__name__)
LOGGED_CLOSES, CLOSE_LOG_INTERVAL = 10, 10.0  # audio clients closed for bad input, logged per interval (s)


class AudioSink(Protocol):
    """Where the audio goes (the live side's PcmFeed): one stream per client, written while there is room."""

    finished: bool

    def begin(self, rate: int) -> None: ...

    def room_for(self, frames: int, rate: int) -> bool: ...

    def write(self, pcm: np.ndarray) -> None: ...

    def end(self) -> None: ...

    @property
    def seconds(self) -> float: ...


class AudioInput:
    """Serves AUDIO_PATH connections into one sink, one client at a time; counts what it took and refused."""

    def __init__(self, sink: AudioSink, *, realtime: bool = True) -> None:
        self.sink = sink
        self.realtime = realtime
        self._busy = False
        self.clients = 0
        self.messages = 0
        self.bytes = 0
        self.closed: dict[int, int] = {}  # connections this input closed, by close code
        self._log = RateLimitedLog(log, LOGGED_CLOSES, CLOSE_LOG_INTERVAL)

    async def handle(self, connection: ServerConnection) -> None:
        """One audio client, from its hello to its leaving (runs in the server's loop, never blocking it)."""
        if self._busy:
            await self._close(connection, CLOSE_TRY_AGAIN, "another audio client is connected: one at a time")
            return
        if self.sink.finished:
            await self._close(connection, CLOSE_POLICY, "this stream's audio has ended")
            return
        self._busy = True
        began = False
        try:
            try:
                hello = await asyncio.wait_for(connection.recv(), HELLO_TIMEOUT_S)
                fmt = parse_audio_hello(hello)
            except TimeoutError:
                await self._close(connection, CLOSE_POLICY, f"no audio hello within {HELLO_TIMEOUT_S:g} s")
                return
            except PcmError as exc:
                await self._close(connection, CLOSE_POLICY, f"bad audio hello: {exc}")
                return
            self.sink.begin(fmt.rate)
            began = True
            self.clients += 1
            ready = {"type": "audio_ready", "buffer_seconds": self.sink.seconds, "realtime": self.realtime}
            await connection.send(json.dumps(ready))
            async for message in connection:
                if isinstance(message, str):
                    await self._close(connection, CLOSE_UNSUPPORTED, "after the hello, send binary PCM messages only")
                    return
                try:
                    pcm = decode_pcm(message, fmt)
                except PcmError as exc:
                    await self._close(connection, CLOSE_INVALID, str(exc))
                    return
                while not self.sink.room_for(len(pcm), fmt.rate):
                    if self.sink.finished or connection.state is not State.OPEN:  # the stream or server is ending
                        return
                    await asyncio.sleep(ROOM_POLL_S)
                if self.sink.finished:
                    return
                self.sink.write(pcm)
                self.messages += 1
                self.bytes += len(message)
        except ConnectionClosed:
            pass
        finally:
            if began:
                self.sink.end()
            self._busy = False

    async def _close(self, connection: ServerConnection, code: int, reason: str) -> None:
        """Close with `code` and a reason cut to what a close frame holds; counted and logged."""
        self.closed[code] = self.closed.get(code, 0) + 1
        self._log.warning("closed audio client: %s (%d)", reason, code)
        await connection.close(code, reason.encode()[:MAX_REASON_BYTES].decode(errors="ignore"))


async def refuse_audio(connection: ServerConnection) -> None:
    """AUDIO_PATH on a server that takes no audio: close at once with the reason."""
    await connection.close(CLOSE_POLICY, "this server takes no audio: start gesturecast stream with --ws-audio")
