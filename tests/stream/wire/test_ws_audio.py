"""The WebSocket audio input with real sockets and a real `websockets` client: an agent's PCM on /audio gives the
poses of `generate` (--fast), bad input is closed with a code and a reason, the token rules are the pose stream's,
and in real time the avatar idles in silence at 30 fps, resumes when audio comes back, and never waits for a client."""

from __future__ import annotations

import asyncio
import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidStatus

from gesturecast.model.features.audio_io import MODEL_SR
from gesturecast.model.features.silence import SILENCE_DBFS
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.stream.cli import main
from gesturecast.stream.live.pcm_sources import PcmFeed
from gesturecast.stream.live.session import SessionOptions, build_engine
from gesturecast.stream.wire.ws_protocol import decode_frame
from gesturecast.stream.wire.ws_server import MAX_MESSAGE, WebSocketServer
from helpers.browser import free_port
from helpers.osc import synthetic_info

SPEECH = "speech/arctic_a0007.wav"
TOKEN = "a-token-of-at-least-16-chars"
HELLO = json.dumps({"type": "audio", "format": "s16le", "rate": MODEL_SR, "channels": 1})


def _speech(data_dir: Path) -> np.ndarray:
    """The ARCTIC sentence, 16 kHz mono int16."""
    samples, rate = sf.read(data_dir / SPEECH, dtype="int16")
    assert rate == MODEL_SR
    return samples


async def _send_speech(
    url: str, samples: np.ndarray, chunk: int = 1600, realtime: bool = False, stay: asyncio.Event | None = None
) -> dict:
    """Connect to /audio, send the hello and `samples` in chunks (at real time if asked), then close (once `stay` is
    set, if given: closing abandons what the server has not read yet); returns the server's ready message."""
    async with connect(url, compression=None, open_timeout=10) as client:
        await client.send(HELLO)
        ready = json.loads(await client.recv())
        start = time.monotonic()
        for first in range(0, len(samples), chunk):
            await client.send(samples[first : first + chunk].astype("<i2").tobytes())
            if realtime:
                await asyncio.sleep(max(0.0, start + (first + chunk) / MODEL_SR - time.monotonic()))
        if stay is not None:
            await stay.wait()
    return ready


def _start(options: SessionOptions) -> tuple[threading.Thread, dict, str]:
    """build_engine + Engine.run in a thread; returns the thread, where its summary lands, and the WebSocket URL."""
    engine, endpoints = build_engine(options, status=None)
    result: dict = {}
    stop = threading.Event()
    thread = threading.Thread(target=lambda: result.update(summary=engine.run(stop=stop)), daemon=True)
    thread.start()
    result["stop"] = stop
    return thread, result, endpoints.ws_url


def test_an_agents_pcm_over_websocket_gives_the_poses_of_generate(data_dir, tmp_path):
    out, offline = tmp_path / "ws.bvh", tmp_path / "generated.bvh"
    options = SessionOptions(
        model="default", ws=f"127.0.0.1:{free_port()}", ws_audio=True, fast=True, record=str(out), seed=1, root="free"
    )
    thread, result, url = _start(options)
    ready = asyncio.run(_send_speech(url + "audio", _speech(data_dir), chunk=1333))
    thread.join(timeout=120)
    assert not thread.is_alive() and ready == {"type": "audio_ready", "buffer_seconds": 30.0, "realtime": False}
    argv = ["generate", "--model", "default", "--wav", str(data_dir / SPEECH), "--out", str(offline), "--seed", "1"]
    assert main(argv) == 0
    streamed, expected = read_bvh(out).world()[1], read_bvh(offline).world()[1]
    assert streamed.shape == expected.shape
    # tolerance: float32 summation order differs between step and sequence paths; BVH keeps 5-6 decimals
    np.testing.assert_allclose(streamed, expected, atol=1e-3)


@pytest.fixture
def audio_server() -> Iterator[tuple[WebSocketServer, PcmFeed]]:
    feed = PcmFeed(2.0)
    with WebSocketServer("127.0.0.1", 0, info=synthetic_info(4, 0), audio=feed, token=TOKEN) as server:
        yield server, feed


async def _closed_with(url: str, *messages: str | bytes) -> tuple[int, str]:
    """Send the messages to /audio and return the close code and reason the server answers with."""
    async with connect(url, compression=None, open_timeout=10, max_size=None) as client:
        try:
            for message in messages:
                await client.send(message)
            while True:
                await asyncio.wait_for(client.recv(), 5)
        except ConnectionClosed as closed:
            return closed.rcvd.code, closed.rcvd.reason


@pytest.mark.parametrize(
    "messages, code, needle",
    [
        (["not json"], 1008, "not valid JSON"),
        ([b"\x00\x01"], 1008, "JSON hello"),
        (['{"type": "audio", "format": "u8", "rate": 16000, "channels": 1}'], 1008, "'u8'"),
        (['{"type": "audio", "format": "s16le", "rate": 1000, "channels": 1}'], 1008, "rate must be"),
        (['{"type": "audio", "format": "s16le", "rate": 16000}'], 1008, "exactly format"),
        ([HELLO, "text"], 1003, "binary PCM"),
        ([HELLO, b"\x00\x01\x02"], 1007, "whole number"),
        (
            ['{"type": "audio", "format": "f32le", "rate": 16000, "channels": 1}', np.float32([np.nan]).tobytes()],
            1007,
            "NaN",
        ),
        ([HELLO, bytes(MAX_MESSAGE + 2)], 1009, ""),
    ],
    ids=["bad-json", "binary-hello", "wrong-format", "bad-rate", "missing-key", "text-after", "partial", "nan", "big"],
)
def test_bad_audio_input_gets_a_close_code_and_reason(audio_server, messages, code, needle):
    server, feed = audio_server
    url = f"ws://127.0.0.1:{server.port}/audio?token={TOKEN}"
    got_code, reason = asyncio.run(_closed_with(url, *messages))
    assert got_code == code and needle in reason, (got_code, reason)
    assert feed.dropped == 0 and not feed.finished  # a bad client ends, the stream does not


def test_one_audio_client_at_a_time_and_the_token_rules(audio_server, data_dir):
    server, feed = audio_server
    url = f"ws://127.0.0.1:{server.port}/audio"

    async def scenario() -> tuple[int, str]:
        with pytest.raises(InvalidStatus) as refused:
            await connect(url, open_timeout=10)
        assert refused.value.response.status_code == 401
        with pytest.raises(InvalidStatus) as wrong:
            await connect(url + "?token=wrong-token-of-16-chars", open_timeout=10)
        assert wrong.value.response.status_code == 403
        async with connect(url, additional_headers={"Authorization": f"Bearer {TOKEN}"}) as first:
            await first.send(HELLO)
            assert json.loads(await first.recv())["type"] == "audio_ready"
            await first.send(_speech(data_dir)[:1600].tobytes())
            second = await _closed_with(f"{url}?token={TOKEN}", HELLO)
        return second

    code, reason = asyncio.run(scenario())
    assert code == 1013 and "another audio client" in reason
    time.sleep(0.2)
    assert feed.available() == 1600 and feed.streams == 1


def test_a_client_ahead_of_real_time_is_held_back_not_dropped(data_dir):
    feed = PcmFeed(0.5)
    speech = np.tile(_speech(data_dir), 3)  # 12 s, 24 times what the feed holds, sent as fast as it goes
    with WebSocketServer("127.0.0.1", 0, info=synthetic_info(4, 0), audio=feed) as server:

        async def scenario() -> list[np.ndarray]:
            played = asyncio.Event()
            sender = asyncio.create_task(_send_speech(f"ws://127.0.0.1:{server.port}/audio", speech, stay=played))
            await asyncio.sleep(0.5)
            assert 0 < feed.available() <= feed.capacity  # the server reads only what fits
            taken, count, deadline = [], 0, time.monotonic() + 60
            while count < len(speech) and time.monotonic() < deadline:
                taken.append(feed.take(1600)[0])
                count += len(taken[-1])
                await asyncio.sleep(0.001)
            played.set()
            await sender
            return taken

        heard = np.concatenate(asyncio.run(scenario()))
    np.testing.assert_array_equal(heard, speech / np.float32(32768.0))  # every sample, in order
    assert feed.dropped == 0


def test_stopping_the_server_ends_a_held_back_client(data_dir):
    feed = PcmFeed(0.5)
    server = WebSocketServer("127.0.0.1", 0, info=synthetic_info(4, 0), audio=feed)
    server.start()

    async def scenario() -> None:
        sender = asyncio.create_task(_send_speech(f"ws://127.0.0.1:{server.port}/audio", np.tile(_speech(data_dir), 3)))
        await asyncio.sleep(0.5)
        started = time.monotonic()
        await asyncio.to_thread(server.stop)  # the handler waits for room that never comes: stop must not hang
        assert time.monotonic() - started < 5
        await asyncio.wait_for(asyncio.gather(sender, return_exceptions=True), 10)

    asyncio.run(scenario())


def test_a_server_without_audio_input_refuses_the_path():
    with WebSocketServer("127.0.0.1", 0, info=synthetic_info(4, 0)) as server:
        code, reason = asyncio.run(_closed_with(f"ws://127.0.0.1:{server.port}/audio", HELLO))
    assert code == 1008 and "--ws-audio" in reason


async def _levels(client: ClientConnection, seconds: float) -> list[tuple[float, float]]:
    """(receive time, audio level) of every pose frame the client gets in `seconds`."""
    frames, end = [], time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        try:
            message = await asyncio.wait_for(client.recv(), left)
        except TimeoutError:
            break
        if isinstance(message, bytes):
            frames.append((time.monotonic(), decode_frame(message).audio_level))
    return frames


def _steady(frames: list[tuple[float, float]], seconds: float) -> None:
    """About 30 frames a second over `seconds`, none later than a few frame periods after the one before."""
    times = np.array([t for t, _ in frames])
    assert abs(len(frames) - 30 * seconds) <= 4, len(frames)
    assert np.diff(times).max() < 0.15, np.diff(times).max()


def test_silence_idles_audio_resumes_and_a_quiet_client_never_stalls(data_dir):
    options = SessionOptions(model="default", ws=f"127.0.0.1:{free_port()}", ws_audio=True, seed=1)
    thread, result, url = _start(options)
    speech = _speech(data_dir)[: MODEL_SR * 3 // 2]

    async def scenario() -> dict[str, list[tuple[float, float]]]:
        seen: dict[str, list[tuple[float, float]]] = {}
        async with connect(url, compression=None, open_timeout=10) as poses:
            await poses.recv()  # the hello
            seen["absent"] = await _levels(poses, 1.0)  # no audio client at all
            async with connect(url + "audio", compression=None) as quiet:
                await quiet.send(HELLO)
                await quiet.recv()
                seen["quiet"] = await _levels(poses, 1.0)  # connected, sending nothing
                busy = await _closed_with(url + "audio", HELLO)
                assert busy[0] == 1013, busy
            sender = asyncio.create_task(_send_speech(url + "audio", speech, chunk=320, realtime=True))
            seen["speech"] = await _levels(poses, 1.6)
            await sender
            seen["after"] = await _levels(poses, 1.0)
            again = asyncio.create_task(_send_speech(url + "audio", speech, chunk=320, realtime=True))
            seen["again"] = await _levels(poses, 1.0)
            await again
        return seen

    try:
        seen = asyncio.run(scenario())
    finally:
        result["stop"].set()
        thread.join(timeout=30)
    for phase in ("absent", "quiet", "speech", "after", "again"):
        _steady(seen[phase], 1.6 if phase == "speech" else 1.0)
    for phase in ("absent", "quiet"):
        assert all(level <= SILENCE_DBFS + 1 for _, level in seen[phase][2:]), phase  # idles as in silence
    assert sum(level > -50 for _, level in seen["speech"]) > 20  # the speech drives the avatar
    assert all(level <= SILENCE_DBFS + 1 for _, level in seen["after"][10:])  # back to silence
    assert sum(level > -50 for _, level in seen["again"]) > 10  # and it resumes
    assert not result["summary"].nonfinite_frames
