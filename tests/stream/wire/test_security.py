"""Network exposure of the WebSocket/HTTP server: loopback by default, a token to listen further, the
Origin and Host checks for browsers, control messages limited in size and rate, static files that cannot
escape the viewer folder, and a fuzz run of 10,000 hostile messages while another client watches for gaps."""

from __future__ import annotations

import asyncio
import itertools
import json
import math
import multiprocessing
import random
import socket
import struct
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from helpers.osc import synthetic_frames, synthetic_info
from helpers.osc import publish_paced
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed, InvalidStatus

from gesturecast.model.core.errors import GesturecastError
from gesturecast.stream.cli import main
from gesturecast.stream.wire.frame import StreamInfo, parse_hostport
from gesturecast.stream.wire.ws_protocol import (
    MAX_CONTROL_BYTES,
    Control,
    ProtocolError,
    StyleControl,
    decode_frame,
    parse_control,
)
from gesturecast.stream.wire.ws_server import (
    CONTROL_RATE,
    MAX_MESSAGE,
    RateLimit,
    WebSocketServer,
    check_exposure,
    is_loopback_host,
    origin_allowed,
    split_host_header,
)

TOKEN = "correct-horse-battery-staple-42"
FPS = 30.0


@pytest.fixture
def info() -> StreamInfo:
    return synthetic_info(30, 24)


def handshake(port: int, headers: dict[str, str], path: str = "/") -> tuple[int, bytes]:
    """Send a raw WebSocket upgrade with exactly these headers; return the HTTP status and the response head."""
    lines = [f"GET {path} HTTP/1.1", "Upgrade: websocket", "Connection: Upgrade",
             "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==", "Sec-WebSocket-Version: 13"]
    lines += [f"{name}: {value}" for name, value in headers.items()]
    with socket.create_connection(("127.0.0.1", port), timeout=5) as sock:
        sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode("latin-1"))
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = sock.recv(4096)
            if not chunk:
                break
            head += chunk
    return int(head.split(b" ", 2)[1]), head


def raw_get(port: int, path: str) -> tuple[int, bytes]:
    """A plain HTTP GET with the request target sent byte for byte (no client-side normalisation)."""
    with socket.create_connection(("127.0.0.1", port), timeout=5) as sock:
        sock.sendall(f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n".encode("latin-1"))
        data = b""
        while chunk := sock.recv(65536):
            data += chunk
    return int(data.split(b" ", 2)[1]), data.partition(b"\r\n\r\n")[2]


def hello_via(url: str, **kwargs: object) -> dict:
    """Connect with `websockets`, return the hello (raises InvalidStatus when the server refuses)."""

    async def scenario() -> dict:
        async with connect(url, compression=None, open_timeout=10, proxy=None, **kwargs) as client:
            return json.loads(await client.recv())

    return asyncio.run(scenario())


def refused_status(url: str, **kwargs: object) -> int:
    """The HTTP status with which the server refuses this connection attempt."""
    with pytest.raises(InvalidStatus) as refused:
        hello_via(url, **kwargs)
    return refused.value.response.status_code


# ---------------------------------------------------------------- exposure: loopback unless a token is given


@pytest.mark.parametrize("host, loopback", [
    ("127.0.0.1", True), ("127.8.9.10", True), ("localhost", True), ("LOCALHOST.", True), ("::1", True),
    ("[::1]", True), ("0.0.0.0", False), ("", False), ("::", False), ("192.0.2.7", False),
    ("example.com", False), ("localhost.example.com", False), ("127.0.0.1.nip.io", False),
])
def test_loopback_detection(host: str, loopback: bool) -> None:
    assert is_loopback_host(host) is loopback


def test_the_default_address_is_loopback_and_only_loopback_listens_without_a_token() -> None:
    from gesturecast.stream.live.session import DEFAULT_HOST, WS_PORT  # imports torch: not at module level

    assert parse_hostport("", DEFAULT_HOST, WS_PORT) == ("127.0.0.1", 8765)
    check_exposure("127.0.0.1", None)
    check_exposure("0.0.0.0", TOKEN)
    for host in ("0.0.0.0", "", "::", "192.0.2.7", "myhost.lan"):
        with pytest.raises(GesturecastError, match="exposes the stream to the network: give --token"):
            check_exposure(host, None)
    for weak in ("short", "x" * 15, "has spaces in it ok", "ünïcödé-but-long-enough"):
        with pytest.raises(GesturecastError, match="at least 16 printable ASCII"):
            check_exposure("0.0.0.0", weak)
    with pytest.raises(GesturecastError, match="exposes"):
        WebSocketServer("0.0.0.0", 0, info=synthetic_info(3, 0))


def test_default_server_is_not_reachable_on_other_interfaces(info: StreamInfo) -> None:
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.connect(("192.0.2.1", 9))  # no packet is sent: this only picks the outgoing interface
        address = probe.getsockname()[0]
    except OSError:
        address = "127.0.0.1"
    finally:
        probe.close()
    if address.startswith("127."):
        pytest.skip(reason="this machine has no non-loopback IPv4 address to probe")
    with WebSocketServer(port=0, info=info) as server:
        assert server.host == "127.0.0.1"
        with pytest.raises(ConnectionRefusedError):
            socket.create_connection((address, server.port), timeout=2).close()
        assert hello_via(f"ws://127.0.0.1:{server.port}/")["type"] == "hello"


@pytest.mark.parametrize("extra, needle", [
    (["--ws", "0.0.0.0:8765"], "exposes the stream to the network"),
    (["--ws", ":8765"], None),  # an empty host is the default loopback one: no error about exposure
    (["--ws", "0.0.0.0:8765", "--token", "tooshort"], "at least 16"),
    (["--token", TOKEN], "give --ws"),
], ids=["all-interfaces", "empty-host-is-loopback", "weak-token", "token-without-ws"])
def test_cli_refuses_exposure_before_opening_anything(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                      monkeypatch: pytest.MonkeyPatch, extra: list[str],
                                                      needle: str | None) -> None:
    monkeypatch.delenv("GESTURECAST_TOKEN", raising=False)
    model = tmp_path / "absent.pt"  # the address checks come first, so this model is never opened
    assert main(["stream", "--model", str(model), "--wav", str(tmp_path / "a.wav"), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    if needle is None:
        assert "absent.pt" in err and "token" not in err
    else:
        assert needle in err and "absent.pt" not in err


def test_cli_token_can_come_from_the_environment(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("GESTURECAST_TOKEN", TOKEN)
    model = tmp_path / "absent.pt"
    assert main(["stream", "--model", str(model), "--wav", str(tmp_path / "a.wav"), "--ws", "0.0.0.0:8765"]) == 2
    assert "absent.pt" in capsys.readouterr().err  # past the exposure check: the token was taken


# ---------------------------------------------------------------- token


@pytest.fixture
def token_server(info: StreamInfo) -> Iterator[WebSocketServer]:
    with WebSocketServer("0.0.0.0", 0, info=info, token=TOKEN) as running:
        yield running


def test_token_is_required_before_the_handshake_completes(token_server: WebSocketServer) -> None:
    base = f"ws://127.0.0.1:{token_server.port}/"
    assert refused_status(base) == 401
    assert refused_status(base + "?token=wrong-token-of-some-length") == 403
    assert refused_status(base, additional_headers={"Authorization": "Bearer " + TOKEN[:-1]}) == 403
    assert refused_status(base + "?token=" + TOKEN[:-1] + "x") == 403
    assert refused_status(base, additional_headers={"Authorization": "Basic " + TOKEN}) == 401
    status, head = handshake(token_server.port, {"Host": f"127.0.0.1:{token_server.port}"})
    assert status == 401 and b"WWW-Authenticate: Bearer" in head
    assert token_server.stats.clients == 0
    assert token_server.stats.refused == {401: 3, 403: 3}
    assert hello_via(base + "?token=" + TOKEN)["type"] == "hello"
    assert hello_via(base + "?v=2&token=" + TOKEN)["type"] == "hello"
    assert hello_via(base, additional_headers={"Authorization": "Bearer " + TOKEN})["type"] == "hello"


def test_refused_client_gets_no_frames_and_others_keep_streaming(token_server: WebSocketServer,
                                                                 info: StreamInfo) -> None:
    async def scenario() -> list[int]:
        good = await connect(f"ws://127.0.0.1:{token_server.port}/?token={TOKEN}", compression=None, proxy=None)
        await good.recv()
        for frame in synthetic_frames(info, 20):
            with pytest.raises(InvalidStatus):
                await connect(f"ws://127.0.0.1:{token_server.port}/", proxy=None, open_timeout=5)
            token_server.publish(frame)
        indices = []
        while len(indices) < 20:
            message = await asyncio.wait_for(good.recv(), 5)
            if isinstance(message, bytes):
                indices.append(decode_frame(message).index)
        await good.close()
        return indices

    assert asyncio.run(scenario()) == list(range(20))


# ---------------------------------------------------------------- Origin and Host (browsers, DNS rebinding)


@pytest.mark.parametrize("origin, host, allowed, ok", [
    (None, "127.0.0.1:8765", (), True),
    ("http://127.0.0.1:8765", "127.0.0.1:8765", (), True),
    ("HTTP://LOCALHOST:8765/", "localhost:8765", (), True),
    ("https://stage.example:8765", "stage.example:8765", (), True),
    ("http://127.0.0.1:8766", "127.0.0.1:8765", (), False),
    ("http://localhost:8765", "127.0.0.1:8765", (), False),
    ("https://evil.example", "127.0.0.1:8765", (), False),
    ("null", "127.0.0.1:8765", (), False),
    ("http://127.0.0.1:8765.evil.example", "127.0.0.1:8765", (), False),
    ("http://localhost:5173", "127.0.0.1:8765", ("http://localhost:5173",), True),
    ("http://anything", "", (), False),
])
def test_origin_rule(origin: str | None, host: str, allowed: tuple[str, ...], ok: bool) -> None:
    assert origin_allowed(origin, host, allowed) is ok


@pytest.mark.parametrize("header, host", [
    ("127.0.0.1:8765", "127.0.0.1"), ("LocalHost:80", "localhost"), ("[::1]:8765", "::1"), ("[::1]", "::1"),
    ("example.com", "example.com"), ("::1", "::1"),
])
def test_host_header_parsing(header: str, host: str) -> None:
    assert split_host_header(header) == host


def test_browsers_from_other_origins_and_rebound_names_are_refused(info: StreamInfo) -> None:
    with WebSocketServer("127.0.0.1", 0, info=info, allowed_origins=("http://localhost:5173",)) as server:
        port, own = server.port, f"127.0.0.1:{server.port}"
        cases = [
            ({"Host": own}, 101),  # a native client: no Origin
            ({"Host": own, "Origin": f"http://{own}"}, 101),  # the viewer page served by this server
            ({"Host": f"localhost:{port}", "Origin": f"http://localhost:{port}"}, 101),
            ({"Host": own, "Origin": "http://localhost:5173"}, 101),  # listed
            ({"Host": own, "Origin": "https://evil.example"}, 403),
            ({"Host": own, "Origin": "null"}, 403),  # a file:// page or a sandboxed frame
            ({"Host": f"evil.example:{port}", "Origin": f"http://evil.example:{port}"}, 403),  # DNS rebinding
            ({"Host": f"evil.example:{port}"}, 403),
            ({}, 403),  # no Host at all
        ]
        for headers, expected in cases:
            assert handshake(port, headers)[0] == expected, headers
        assert server.stats.refused == {403: 5}
        assert refused_status(f"ws://127.0.0.1:{port}/", origin="https://evil.example") == 403


def test_non_loopback_server_checks_origin_against_the_host_it_was_reached_by(token_server: WebSocketServer) -> None:
    port = token_server.port
    auth = {"Authorization": f"Bearer {TOKEN}"}
    assert handshake(port, {"Host": f"stage.lan:{port}", "Origin": f"http://stage.lan:{port}", **auth})[0] == 101
    assert handshake(port, {"Host": f"stage.lan:{port}", "Origin": "http://evil.example", **auth})[0] == 403
    assert handshake(port, {"Host": f"stage.lan:{port}", **auth})[0] == 101


# ---------------------------------------------------------------- control messages: size and rate


def test_rate_limit_bucket() -> None:
    limit = RateLimit(20.0)
    allowed = [limit.allow(now=100.0) for _ in range(30)]
    assert allowed == [True] * 20 + [False] * 10
    assert [limit.allow(now=100.25) for _ in range(6)] == [True] * 5 + [False]  # 0.25 s refills 5
    assert [limit.allow(now=200.0) for _ in range(21)].count(True) == 20  # the burst never exceeds 20


def test_controls_over_the_rate_are_ignored_and_counted(info: StreamInfo) -> None:
    controls: list[Control] = []
    burst = 200
    with WebSocketServer("127.0.0.1", 0, info=info, on_control=controls.append) as server:
        async def scenario() -> tuple[int, int, int]:
            client = await connect(f"ws://127.0.0.1:{server.port}/", compression=None, proxy=None)
            await client.recv()
            started = time.monotonic()
            for _ in range(burst):
                await client.send('{"type": "pause", "paused": false}')
            await client.send("{}")  # an invalid one that the limit also swallows
            while sum(_control_counts(server)) < burst + 1:
                await asyncio.sleep(0.01)
            elapsed = time.monotonic() - started
            first = _control_counts(server)
            await asyncio.sleep(0.5)
            for _ in range(5):
                await client.send('{"type": "style", "name": "lively"}')
            while sum(_control_counts(server)) < burst + 6:
                await asyncio.sleep(0.01)
            after = _control_counts(server)
            await client.close()
            return first, elapsed, after

        (accepted, rejected, limited), elapsed, after = asyncio.run(scenario())
    allowance = CONTROL_RATE * (1 + elapsed)
    assert CONTROL_RATE <= accepted <= allowance and rejected <= 1 and accepted + rejected + limited == burst + 1
    assert limited >= burst + 1 - allowance
    assert after[0] == accepted + 5  # half a second later the bucket has room again
    assert controls[-5:] == [StyleControl("lively")] * 5 and len(controls) == accepted + 5


def _control_counts(server: WebSocketServer) -> tuple[int, int, int]:
    """(accepted, rejected, limited) of the one client (zeros until the server has registered it)."""
    clients = server.stats.per_client
    if not clients:
        return 0, 0, 0
    (stats,) = clients
    return stats.controls_accepted, stats.controls_rejected, stats.controls_limited


def test_clients_beyond_the_cap_are_refused_until_one_leaves(info: StreamInfo) -> None:
    with WebSocketServer("127.0.0.1", 0, info=info, max_clients=2) as server:
        url = f"ws://127.0.0.1:{server.port}/"

        async def scenario() -> tuple[list[int], dict]:
            first = await connect(url, compression=None, proxy=None)
            second = await connect(url, compression=None, proxy=None)
            await first.recv(), await second.recv()
            statuses = []
            try:
                await connect(url, compression=None, proxy=None)
            except InvalidStatus as refused:
                statuses.append(refused.response.status_code)
            await first.close()
            for _ in range(100):  # the server drops the first client once its close handshake is done
                if len(server.stats.per_client) < 2:
                    break
                await asyncio.sleep(0.02)
            async with connect(url, compression=None, proxy=None) as third:
                hello = json.loads(await third.recv())
            await second.close()
            return statuses, hello

        statuses, hello = asyncio.run(scenario())
    assert statuses == [503]
    assert hello["type"] == "hello"
    assert server.stats.refused == {503: 1}


def test_oversized_message_closes_only_that_connection(info: StreamInfo) -> None:
    with WebSocketServer("127.0.0.1", 0, info=info) as server:
        async def scenario() -> tuple[int | None, list[int]]:
            url = f"ws://127.0.0.1:{server.port}/"
            watcher = await connect(url, compression=None, proxy=None)
            attacker = await connect(url, compression=None, proxy=None, max_size=None)
            await watcher.recv(), await attacker.recv()
            await attacker.send("x" * (MAX_MESSAGE + 1))
            with pytest.raises(ConnectionClosed):
                while True:
                    await asyncio.wait_for(attacker.recv(), 5)
            code = attacker.close_code
            for frame in synthetic_frames(info, 5):
                server.publish(frame)
                await asyncio.sleep(1 / 30)
            messages = [await asyncio.wait_for(watcher.recv(), 5) for _ in range(6)]  # the style, then 5 frames
            indices = [decode_frame(m).index for m in messages if isinstance(m, bytes)]
            await watcher.close()
            return code, indices

        code, indices = asyncio.run(scenario())
    assert code == 1009 and indices == list(range(5))
    with pytest.raises(ProtocolError, match=f"over {MAX_CONTROL_BYTES} bytes"):
        parse_control('{"type": "style", "name": "' + "é" * MAX_CONTROL_BYTES + '"}')


# ---------------------------------------------------------------- static files stay inside the viewer folder


@pytest.fixture
def viewer(tmp_path: Path, info: StreamInfo) -> Iterator[WebSocketServer]:
    root = tmp_path / "viewer"
    (root / "js").mkdir(parents=True)
    (root / "index.html").write_text("<title>viewer</title>")
    (root / "js" / "app.js").write_text("// app")
    (tmp_path / "secret.txt").write_text("SECRET")
    (root / "js" / "up").symlink_to(tmp_path)
    with WebSocketServer("127.0.0.1", 0, info=info, static_dir=root) as running:
        yield running


@pytest.mark.parametrize("path", [
    "/..%2Fsecret.txt", "/js/%2e%2e/%2e%2e/secret.txt", "/.%2e/secret.txt", "/%2e./secret.txt",
    "/js/..%252f..%252fsecret.txt", "/%25252e%25252e/secret.txt", "/%c0%ae%c0%ae/secret.txt",
    "/%e0%80%ae%e0%80%ae/secret.txt", "/%ef%bc%8e%ef%bc%8e/secret.txt", "/js/..;/..;/secret.txt",
    "/js/up/secret.txt", "/js/up", "//secret.txt", "/js//../../secret.txt", "/..\\secret.txt",
    "/js/app.js%00.html", "/%2fetc/passwd", "/js/app.js/..%2f..%2f..%2fsecret.txt",
    "http://127.0.0.1/../secret.txt", "/....//secret.txt", "/js/./../../secret.txt",
])
def test_static_serving_cannot_escape_the_viewer_folder(viewer: WebSocketServer, path: str) -> None:
    status, body = raw_get(viewer.port, path)
    assert b"SECRET" not in body, (status, body)
    assert status in (400, 404) or body == b"<title>viewer</title>", (status, body)  # "//x" names the host x


def test_static_serving_still_serves_the_viewer(viewer: WebSocketServer) -> None:
    assert raw_get(viewer.port, "/") == (200, b"<title>viewer</title>")
    assert raw_get(viewer.port, "/js/app.js?x=../../secret.txt") == (200, b"// app")
    assert raw_get(viewer.port, "/js/%61pp.js") == (200, b"// app")


# ---------------------------------------------------------------- fuzzing

VALID = ['{"type": "style", "name": "lively"}', '{"type": "blend", "name": "calm", "weight": 0.5}',
         '{"type": "variation", "seed": 3, "temperature": 0.5}', '{"type": "pause", "paused": true}']
VALUES = [None, True, False, 0, -1, 1.5, 2**70, -(2**70), 1e308, "", "x" * 300, "lively", "\u0000", "\ud800",
          [], {}, [[[]]], {"a": {"b": 1}}, "NaN", "\u202e", 0.5, 10.0, 10.0001]


def fuzz_message(rng: random.Random) -> str | bytes:
    """One random, usually malformed control message (JSON mutations, random text and bytes, oversize)."""
    kind = rng.randrange(8)
    if kind == 0:
        return rng.randbytes(rng.randrange(0, 300))
    if kind == 1:
        return "".join(chr(rng.randrange(32, 0x2FF)) for _ in range(rng.randrange(0, 200)))
    if kind == 2:
        text = rng.choice(VALID)
        return text[: rng.randrange(len(text))]
    if kind == 3:
        depth = rng.randrange(1, 5000)
        return "[" * depth + "]" * rng.randrange(depth + 1)
    if kind == 4:
        return '{"type": "style", "name": "' + "n" * rng.randrange(MAX_CONTROL_BYTES - 40, 3 * MAX_CONTROL_BYTES) + '"}'
    if kind == 5:
        text = list(rng.choice(VALID))
        for _ in range(rng.randrange(1, 4)):
            text[rng.randrange(len(text))] = chr(rng.randrange(0, 128))
        return "".join(text)
    message = json.loads(rng.choice(VALID))
    for _ in range(rng.randrange(1, 3)):
        key = rng.choice([*message, "type", "name", "weight", "seed", "temperature", "paused", "extra"])
        if rng.random() < 0.3:
            message.pop(key, None)
        else:
            message[key] = rng.choice(VALUES + ["style", "blend", "variation", "pause"])
    return json.dumps(message, allow_nan=True)


def test_parse_control_fuzz_only_ever_raises_protocol_error() -> None:
    rng = random.Random(8)
    outcomes = {"ok": 0, "refused": 0}
    for _ in range(10_000):
        message = fuzz_message(rng)
        try:
            control = parse_control(message)
        except ProtocolError:
            outcomes["refused"] += 1
            continue
        outcomes["ok"] += 1
        assert control is None or type(control).__name__.endswith("Control")
    assert outcomes["refused"] > 8000 and outcomes["ok"] > 0


def malformed_frames(rng: random.Random) -> list[bytes]:
    """Raw WebSocket frames that break the protocol in different ways (each sent after a valid handshake)."""
    mask = b"\x01\x02\x03\x04"

    def masked(payload: bytes) -> bytes:
        return bytes(b ^ mask[i % 4] for i, b in enumerate(payload))

    return [
        b"\x81\x05hello",  # unmasked client frame
        b"\x83\x80" + mask,  # reserved opcode 3
        b"\xc1\x85" + mask + masked(b"hello"),  # RSV1 set without an extension
        b"\x81\x82" + mask + masked(b"\xff\xfe"),  # text frame that is not UTF-8
        b"\x89\xfe" + struct.pack(">H", 200) + mask + masked(b"p" * 200),  # control frame over 125 bytes
        b"\x09\x80" + mask,  # fragmented ping
        b"\x81\xff" + struct.pack(">Q", 2**63 - 1) + mask,  # absurd length
        b"\x01\x83" + mask + masked(b"abc") + b"\x82\x80" + mask,  # new data frame inside a fragmented one
        b"\x88\x81" + mask + masked(b"\x03"),  # close frame with a 1-byte payload
        rng.randbytes(64),
    ]


def raw_attack(port: int, payload: bytes) -> None:
    """Complete a handshake on a raw socket, send `payload`, read until the server hangs up."""
    with socket.create_connection(("127.0.0.1", port), timeout=5) as sock:
        sock.sendall(f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                     "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n".encode())
        sock.sendall(payload)
        deadline = time.monotonic() + 5
        try:
            while time.monotonic() < deadline and sock.recv(65536):
                pass
        except (ConnectionResetError, TimeoutError):
            pass


FUZZ_SEED, FUZZ_MESSAGES, FUZZ_CONNECTIONS = 1, 10_000, 5
FUZZ_RATE = 400.0  # messages per second on each connection: 20 times the rate limit


def attacker_process(port: int, queue: multiprocessing.Queue) -> None:
    """In its own process, as an attacker would be: FUZZ_MESSAGES hostile messages over FUZZ_CONNECTIONS
    connections, and raw malformed frames on fresh connections alongside."""
    rng = random.Random(FUZZ_SEED)
    messages = [fuzz_message(rng) for _ in range(FUZZ_MESSAGES)]
    url = f"ws://127.0.0.1:{port}/"

    async def fuzzer(batch: list[str | bytes]) -> None:
        async with connect(url, compression=None, proxy=None, max_size=None) as client:
            await client.recv()
            started = time.monotonic()
            for index, message in enumerate(batch):
                await client.send(message)
                await asyncio.sleep(max(0.0, started + index / FUZZ_RATE - time.monotonic()))

    def raw_attacks() -> None:
        for payload in malformed_frames(random.Random(FUZZ_SEED)) * 3:
            raw_attack(port, payload)

    async def attack() -> None:
        await asyncio.gather(*(fuzzer(messages[k::FUZZ_CONNECTIONS]) for k in range(FUZZ_CONNECTIONS)),
                             asyncio.to_thread(raw_attacks))

    asyncio.run(attack())
    queue.put("done")


class LoopStalls:
    """Watches a server's event loop from inside it: every tick of TICK s records the wall time it took and the
    CPU time the server thread used meanwhile, telling a loop busy with input from one the OS descheduled."""

    TICK = 0.005

    def __init__(self, server: WebSocketServer) -> None:
        self.ticks: list[tuple[float, float]] = []
        self._running = True
        self._future = asyncio.run_coroutine_threadsafe(self._watch(), server._loop)  # test-only peek

    async def _watch(self) -> None:
        while self._running:
            wall, cpu = time.perf_counter(), time.thread_time()
            await asyncio.sleep(self.TICK)
            self.ticks.append((time.perf_counter() - wall, time.thread_time() - cpu))

    def stop(self) -> None:
        self._running = False
        self._future.result(timeout=5)

    @property
    def cpu_seconds(self) -> float:
        """CPU time the server thread used while watched."""
        return sum(cpu for _, cpu in self.ticks)

    def descheduled_frames(self, fps: float) -> int:
        """Frame periods lost in ticks longer than a frame during which the thread mostly did not run."""
        return sum(math.ceil(wall * fps) for wall, cpu in self.ticks if wall > 1 / fps and cpu < 0.5 * wall)


def test_fuzzing_leaves_the_stream_and_other_clients_untouched(info: StreamInfo) -> None:
    """10,000 hostile messages plus raw malformed frames from another process, while a watching client must
    see every frame in order. The rate limit is lifted so every message reaches the parser (the worst case).
    A frame can only go missing when the server loop falls a whole frame period behind: the loop must never
    be busy that long; if the OS deschedules the process (a shared, overloaded machine), that is reported."""
    controls: list[Control] = []
    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    attack_over = threading.Event()
    with WebSocketServer("127.0.0.1", 0, info=info, on_control=controls.append, control_rate=1e9) as server:
        url = f"ws://127.0.0.1:{server.port}/"
        stalls = LoopStalls(server)

        def publish_during_attack() -> int:
            frames = synthetic_frames(info, 10**6)
            return publish_paced(server, itertools.takewhile(lambda _: not attack_over.is_set(), frames))

        async def scenario() -> tuple[list[int], int, int]:
            watcher = await connect(url, compression=None, proxy=None)
            await watcher.recv()
            publishing = asyncio.create_task(asyncio.to_thread(publish_during_attack))
            attacker = context.Process(target=attacker_process, args=(server.port, queue), daemon=True)
            attacker.start()
            received: list[int] = []
            while not publishing.done() or len(received) < publishing.result():
                try:
                    message = await asyncio.wait_for(watcher.recv(), 0.5)
                except TimeoutError:
                    if publishing.done():
                        break
                    continue
                if isinstance(message, bytes):
                    received.append(decode_frame(message).index)
                if not attack_over.is_set() and not queue.empty():
                    attack_over.set()
            await asyncio.to_thread(attacker.join, 10)
            late = await connect(url, compression=None, proxy=None)  # the server still accepts newcomers
            hello = json.loads(await late.recv())
            await late.close()
            await watcher.close()
            return received, await publishing, len(hello["joint_names"])

        received, published, joints = asyncio.run(scenario())
        stalls.stop()
        stats = server.stats
    missing = sorted(set(range(published)) - set(received))
    excused = stalls.descheduled_frames(FPS)
    cpu_per_message = stalls.cpu_seconds / FUZZ_MESSAGES
    print(f"fuzz: {published} frames published during the attack, the watcher missed {len(missing)} "
          f"(frame periods the OS descheduled the server: {excused}); server CPU {cpu_per_message * 1e6:.0f} us "
          f"per hostile message")
    assert received == sorted(received) and received[-1] == published - 1 and published >= 30
    assert len(missing) <= excused, f"the watching client saw a gap that the machine's load does not explain: {missing}"
    assert len(missing) == stats.frames_coalesced
    assert cpu_per_message < 300e-6, "hostile messages cost the server too much CPU"
    assert joints == info.joint_count
    rng = random.Random(FUZZ_SEED)
    valid = [m for m in (fuzz_message(rng) for _ in range(FUZZ_MESSAGES)) if _parses(m)]
    assert len(controls) == len(valid) > 0
    assert all(isinstance(c, Control) for c in controls)


def _parses(message: str | bytes) -> bool:
    try:
        return parse_control(message) is not None
    except ProtocolError:
        return False

