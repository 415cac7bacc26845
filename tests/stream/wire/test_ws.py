"""WebSocket protocol and server: real sockets, real `websockets` clients, real HTTP requests."""

from __future__ import annotations

import asyncio
import http.client
import json
import multiprocessing
import socket
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from websockets.asyncio.client import ClientConnection, connect

from gesturecast.model.core.errors import GesturecastError
from gesturecast.stream.wire.frame import StreamInfo
from gesturecast.stream.wire.ws_protocol import (
    MAX_CONTROL_BYTES,
    BlendControl,
    Control,
    PauseControl,
    ProtocolError,
    StyleControl,
    VariationControl,
    decode_frame,
    encode_frame,
    frame_size,
    hello_message,
    parse_control,
)
from gesturecast.stream.wire.ws_server import ClientStats, WebSocketServer
from helpers.osc import synthetic_frames, synthetic_info
from helpers.ws import publish_paced

FPS = 30.0


@pytest.fixture
def info() -> StreamInfo:
    return synthetic_info(30, 24)


@pytest.fixture
def server(info: StreamInfo) -> Iterator[WebSocketServer]:
    controls: list[Control] = []
    # no rate limit here: these tests send bursts of controls; test_security.py tests the default limit
    with WebSocketServer("127.0.0.1", 0, info=info, on_control=controls.append, control_rate=1e9) as running:
        running.received_controls = controls  # type: ignore[attr-defined]
        yield running


def url(server: WebSocketServer) -> str:
    return f"ws://127.0.0.1:{server.port}/"


async def open_client(server: WebSocketServer) -> tuple[ClientConnection, dict]:
    """Connect and read the hello."""
    client = await connect(url(server), compression=None, open_timeout=10)
    return client, json.loads(await client.recv())


async def read_frames(client: ClientConnection, count: int, delays: list[float] | None = None) -> list[bytes]:
    """Binary messages received until `count` arrived or none came for 2 s; records each frame's delay."""
    frames: list[bytes] = []
    try:
        while len(frames) < count:
            message = await asyncio.wait_for(client.recv(), timeout=2.0)
            if isinstance(message, bytes):
                if delays is not None:
                    delays.append(time.perf_counter() - decode_frame(message).time)
                frames.append(message)
    except TimeoutError:
        pass
    return frames


# ---------------------------------------------------------------- protocol (pure)


def test_frame_round_trip_and_layout_in_hello(info: StreamInfo) -> None:
    hello = json.loads(hello_message(info))
    assert hello["type"] == "hello" and hello["joint_names"] == list(info.joint_names)
    assert hello["parents"] == list(info.parents) and hello["humanoid_bones"] == list(info.humanoid_bones)
    assert hello["fps"] == FPS and hello["units"] == "m" and hello["styles"] == ["calm", "lively"]
    np.testing.assert_allclose(hello["rest_offsets"], info.rest_offsets)
    layout = hello["binary"]
    assert layout["endianness"] == "little" and layout["header_bytes"] == 24
    for frame in synthetic_frames(info, 5):
        data = encode_frame(frame)
        assert len(data) == layout["frame_bytes"] == frame_size(30, 24) == 24 + 4 * (7 + 7 * 30 + 4 * 24)
        assert data[:4] == b"GCF1" and int.from_bytes(data[4:8], "little") == frame.index
        decoded = decode_frame(data)
        assert (decoded.index, decoded.time) == (frame.index, frame.time)
        assert decoded.audio_level == np.float32(frame.audio_level)
        for name in ("root_position", "root_rotation", "local_rotations", "world_positions", "humanoid_rotations"):
            np.testing.assert_array_equal(getattr(decoded, name), getattr(frame, name).astype(np.float32))


def test_decode_frame_refuses_bad_frames(info: StreamInfo) -> None:
    data = encode_frame(next(synthetic_frames(info, 1)))
    for bad in (data[:10], b"XXXX" + data[4:], data[:-4], data + b"\x00" * 4):
        with pytest.raises(ProtocolError):
            decode_frame(bad)


@pytest.mark.parametrize(
    "text, expected",
    [
        ('{"type": "style", "name": "lively"}', StyleControl("lively")),
        ('{"type": "blend", "name": "calm", "weight": 0.25}', BlendControl("calm", 0.25)),
        ('{"type": "blend", "name": "calm", "weight": 1}', BlendControl("calm", 1.0)),
        ('{"type": "variation", "seed": 7, "temperature": 0.5}', VariationControl(7, 0.5)),
        ('{"type": "pause", "paused": false}', PauseControl(False)),
        ("   ", None),
    ],
)
def test_parse_control_accepts_valid_messages(text: str, expected: Control | None) -> None:
    assert parse_control(text) == expected


MALFORMED: list[str | bytes] = [
    "not json",
    "{",
    "[]",
    "null",
    "42",
    '"style"',
    "{}",
    '{"type": 3}',
    '{"type": "explode"}',
    '{"type": "style"}',
    '{"type": "style", "name": 5}',
    '{"type": "style", "name": ""}',
    '{"type": "style", "name": "x", "extra": 1}',
    '{"type": "style", "name": "a\\u0000b"}',
    '{"type": "style", "name": "' + "n" * 200 + '"}',
    '{"type": "blend", "name": "a", "weight": 2}',
    '{"type": "blend", "name": "a", "weight": "1"}',
    '{"type": "blend", "name": "a", "weight": NaN}',
    '{"type": "blend", "name": "a", "weight": true}',
    '{"type": "blend", "name": "a", "weight": -Infinity}',
    '{"type": "blend", "name": "a"}',
    '{"type": "variation", "seed": -1, "temperature": 1}',
    '{"type": "variation", "seed": 1.5, "temperature": 1}',
    '{"type": "variation", "seed": true, "temperature": 1}',
    '{"type": "variation", "seed": 1, "temperature": 1e9}',
    '{"type": "variation", "seed": 1' + "0" * 30 + ', "temperature": 1}',
    '{"type": "pause", "paused": "yes"}',
    '{"type": "pause", "paused": 1}',
    '{"type": "pause"}',
    '{"type": "style", "name": "' + "x" * (MAX_CONTROL_BYTES + 10) + '"}',
    "[" * 3000,
    b"\x00\x01\x02",
    b'{"type": "pause", "paused": true}',
]


@pytest.mark.parametrize("message", MALFORMED, ids=range(len(MALFORMED)))
def test_parse_control_refuses_malformed_messages(message: str | bytes) -> None:
    with pytest.raises(ProtocolError):
        parse_control(message)


# ---------------------------------------------------------------- server


def test_client_gets_hello_style_and_every_frame(server: WebSocketServer, info: StreamInfo) -> None:
    async def scenario() -> tuple[dict, list[str | bytes]]:
        client, hello = await open_client(server)
        for frame in synthetic_frames(info, 30):  # at 30 fps: much faster, the server may coalesce frames
            server.publish(frame)
            await asyncio.sleep(1 / FPS)
        messages = [await asyncio.wait_for(client.recv(), 5) for _ in range(31)]
        await client.close()
        return hello, messages

    hello, messages = asyncio.run(scenario())
    assert hello == json.loads(hello_message(info))
    assert json.loads(messages[0]) == {"type": "style", "name": "calm"}
    for message, frame in zip(messages[1:], synthetic_frames(info, 30)):
        assert message == encode_frame(frame)
    assert server.stats.frames_published == 30


def test_fifty_clients_each_get_nearly_every_frame(server: WebSocketServer, info: StreamInfo) -> None:
    frames = 90  # 3 s at 30 fps

    async def scenario() -> list[int]:
        clients = [client for client, _ in await asyncio.gather(*(open_client(server) for _ in range(50)))]
        readers = [asyncio.create_task(read_frames(client, frames)) for client in clients]
        published = await asyncio.to_thread(publish_paced, server, synthetic_frames(info, frames))
        counts = [len(received) for received in await asyncio.gather(*readers)]
        await asyncio.gather(*(client.close() for client in clients))
        assert published == frames
        return counts

    counts = asyncio.run(scenario())
    print(f"50 clients: min {min(counts)} / {frames} frames, {sum(counts)} in all")
    # the 50 readers share this process with the server: on a loaded machine a reader can stall for a few frame
    # periods, and the server skips it while its buffer is full (by design: a slow client never holds the others
    # back); one CI run saw 81 of 90 for one client
    assert len(counts) == 50 and sum(counts) >= 0.99 * 50 * frames and min(counts) >= 0.85 * frames


def stalled_client(port: int) -> socket.socket:
    """A client that completes the WebSocket handshake with a tiny receive buffer and then never reads."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect(("127.0.0.1", port))
    sock.sendall(
        f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n".encode()
    )
    response = b""
    while b"\r\n\r\n" not in response:
        response += sock.recv(1)
    assert response.startswith(b"HTTP/1.1 101"), response
    return sock


def reader_process(address: str, clients: int, count: int, queue: multiprocessing.Queue) -> None:
    """In a separate process (as real receivers are): `clients` readers, reporting frame counts and delays."""

    async def main() -> None:
        connections = [await connect(address, compression=None) for _ in range(clients)]
        for connection in connections:
            await connection.recv()  # the hello
        queue.put("ready")
        delays: list[float] = []
        received = await asyncio.gather(*(read_frames(connection, count, delays) for connection in connections))
        for connection in connections:
            await connection.close()
        queue.put(([len(frames) for frames in received], delays))

    asyncio.run(main())


def delay_run(frames: int, limit: int, stall: bool) -> tuple[list[int], float, ClientStats | None]:
    """Stream big frames to 3 reading clients (in another process, as real receivers are) and, with `stall`,
    to one that never reads; return the readers' frame counts, their delay p99 and the stuck client's stats."""
    big = synthetic_info(300, 24)  # ~8.8 KB frames fill a stuck connection quickly
    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    with WebSocketServer("127.0.0.1", 0, info=big, buffer_limit=limit) as server:
        stuck = stalled_client(server.port) if stall else None
        readers = context.Process(target=reader_process, args=(url(server), 3, frames, queue), daemon=True)
        readers.start()
        assert queue.get(timeout=30) == "ready"
        publish_paced(server, synthetic_frames(big, frames), fps=60.0)
        counts, delays = queue.get(timeout=30)
        readers.join(timeout=10)
        stuck_stats = None
        if stuck is not None:
            port = stuck.getsockname()[1]
            (stuck_stats,) = [client for client in server.stats.per_client if client.address.endswith(f":{port}")]
            stuck.close()
    return counts, float(np.percentile(delays, 99)), stuck_stats


def test_client_that_never_reads_delays_nobody_and_stays_bounded() -> None:
    # The bound: the others' delay p99 stays under 5 ms. A server that waited for the stuck client would
    # break it in every run. When the shared test machine is overloaded, its scheduling alone pushes the
    # p99 over 5 ms; a run without the stuck client then shows that, and the stuck run must stay level with it.
    limit, frames = 64 * 1024, 120
    runs = []
    for _ in range(3):
        counts, p99, stuck_stats = delay_run(frames, limit, stall=True)
        assert stuck_stats is not None
        print(
            f"never-reading client: others' delay p99 {p99 * 1e3:.2f} ms; its buffer max"
            f" {stuck_stats.max_buffered} B, skipped {stuck_stats.frames_skipped} of {frames}"
        )
        assert counts == [frames] * 3
        assert stuck_stats.frames_skipped > 0
        assert stuck_stats.max_buffered <= limit + frame_size(300, 24) + 64
        if p99 < 5e-3:
            return
        control_counts, control_p99, _ = delay_run(frames, limit, stall=False)
        print(f"same run without it (machine load): p99 {control_p99 * 1e3:.2f} ms")
        assert control_counts == [frames] * 3
        if control_p99 >= 5e-3 and p99 <= 1.5 * control_p99:
            return
        runs.append((p99, control_p99))
    pytest.fail(f"others' delay p99 (with, without the stuck client): {runs}")


def test_malformed_control_messages_are_ignored_and_streaming_continues(
    server: WebSocketServer, info: StreamInfo
) -> None:
    bad = [MALFORMED[index % len(MALFORMED)] for index in range(200)]
    bad[-1] = "x" * 20_000  # over the 4 KB control limit, under the connection's size limit

    async def scenario() -> int:
        client, _ = await open_client(server)
        reader = asyncio.create_task(read_frames(client, 60))
        publisher = asyncio.create_task(asyncio.to_thread(publish_paced, server, synthetic_frames(info, 60), 120.0))
        for message in bad:
            await client.send(message)
        await client.send('{"type": "style", "name": "lively"}')
        await publisher
        received = len(await reader)
        for _ in range(500):  # the valid message comes last: once it is handled, all 200 were
            if server.received_controls:  # type: ignore[attr-defined]
                break
            await asyncio.sleep(0.01)
        (stats,) = server.stats.per_client
        await client.close()
        assert (stats.controls_rejected, stats.controls_accepted) == (200, 1)
        return received

    assert asyncio.run(scenario()) == 60
    assert server.received_controls == [StyleControl("lively")]  # type: ignore[attr-defined]


def test_address_in_use_is_a_user_error(info: StreamInfo) -> None:
    with WebSocketServer("127.0.0.1", 0, info=info) as first:
        with pytest.raises(GesturecastError, match=f"cannot listen on 127.0.0.1:{first.port}: address in use"):
            WebSocketServer("127.0.0.1", first.port, info=info).start()


def test_stop_frees_the_port_and_ends_the_thread(info: StreamInfo) -> None:
    server = WebSocketServer("127.0.0.1", 0, info=info)
    server.start()
    port = server.port
    server.stop()
    server.stop()
    assert not any(thread.name == "gesturecast-websocket" for thread in threading.enumerate())
    again = WebSocketServer("127.0.0.1", port, info=info)
    again.start()
    again.stop()


# ---------------------------------------------------------------- static files


@pytest.fixture
def static_server(tmp_path: Path, info: StreamInfo) -> Iterator[WebSocketServer]:
    root = tmp_path / "web"
    (root / "js").mkdir(parents=True)
    (root / "index.html").write_text("<!doctype html><title>viewer</title>")
    (root / "js" / "app.js").write_text("console.log('hi');")
    (root / ".hidden").write_text("secret")
    (tmp_path / "outside.txt").write_text("outside")
    (root / "link.txt").symlink_to(tmp_path / "outside.txt")
    with WebSocketServer("127.0.0.1", 0, info=info, static_dir=root) as running:
        yield running


def http_get(port: int, path: str) -> tuple[int, bytes]:
    """GET `path` exactly as written (http.client does not normalise dot segments)."""
    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    try:
        connection.request("GET", path)
        response = connection.getresponse()
        return response.status, response.read()
    finally:
        connection.close()


def test_static_files_are_served(static_server: WebSocketServer) -> None:
    base = f"http://127.0.0.1:{static_server.port}"
    with urllib.request.urlopen(base + "/", timeout=5) as response:
        assert response.status == 200 and response.read() == b"<!doctype html><title>viewer</title>"
        assert response.headers["Content-Type"].startswith("text/html")
    with urllib.request.urlopen(base + "/js/app.js?v=1", timeout=5) as response:
        assert response.read() == b"console.log('hi');"
    with pytest.raises(urllib.error.HTTPError) as missing:
        urllib.request.urlopen(base + "/nothing.html", timeout=5)
    assert missing.value.code == 404
    missing.value.close()

    async def still_streams() -> dict:
        client, hello = await open_client(static_server)
        await client.close()
        return hello

    assert asyncio.run(still_streams())["type"] == "hello"


@pytest.mark.parametrize(
    "path",
    [
        "/../outside.txt",
        "/js/../../outside.txt",
        "/%2e%2e/outside.txt",
        "/%2E%2E%2Foutside.txt",
        "/js/..%2f..%2foutside.txt",
        "/%252e%252e/outside.txt",
        "/..%5coutside.txt",
        "/link.txt",
        "/.hidden",
        "/%00index.html",
        "/%ff",
    ],
)
def test_traversal_and_hidden_paths_are_refused(static_server: WebSocketServer, path: str) -> None:
    status, body = http_get(static_server.port, path)
    assert status == 404 and b"outside" not in body and b"secret" not in body
