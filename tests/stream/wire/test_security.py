"""Network exposure of the WebSocket/HTTP server: loopback by default, a token to listen further, the
Origin and Host checks for browsers, control messages limited in size and rate, static files that cannot
escape the viewer folder (the fuzz run of hostile messages is in test_security_fuzz.py)."""

from __future__ import annotations

import asyncio
import json
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed, InvalidStatus

from gesturecast.model.core.errors import GesturecastError
from gesturecast.stream.cli import main
from gesturecast.stream.wire.addresses import DEFAULT_HOST, WS_PORT, parse_hostport
from gesturecast.stream.wire.frame import StreamInfo
from gesturecast.stream.wire.ws_access import check_exposure, is_loopback_host, origin_allowed, split_host_header
from gesturecast.stream.wire.ws_protocol import (
    MAX_CONTROL_BYTES,
    Control,
    ProtocolError,
    StyleControl,
    decode_frame,
    parse_control,
)
from gesturecast.stream.wire.ws_server import CONTROL_RATE, MAX_MESSAGE, RateLimit, WebSocketServer
from helpers.osc import synthetic_frames, synthetic_info

TOKEN = "correct-horse-battery-staple-42"


@pytest.fixture
def info() -> StreamInfo:
    return synthetic_info(30, 24)


def handshake(port: int, headers: dict[str, str], path: str = "/") -> tuple[int, bytes]:
    """Send a raw WebSocket upgrade with exactly these headers; return the HTTP status and the response head."""
    lines = [
        f"GET {path} HTTP/1.1",
        "Upgrade: websocket",
        "Connection: Upgrade",
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==",
        "Sec-WebSocket-Version: 13",
    ]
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


@pytest.mark.parametrize(
    "host, loopback",
    [
        ("127.0.0.1", True),
        ("127.8.9.10", True),
        ("localhost", True),
        ("LOCALHOST.", True),
        ("::1", True),
        ("[::1]", True),
        ("0.0.0.0", False),
        ("", False),
        ("::", False),
        ("192.0.2.7", False),
        ("example.com", False),
        ("localhost.example.com", False),
        ("127.0.0.1.nip.io", False),
    ],
)
def test_loopback_detection(host: str, loopback: bool) -> None:
    assert is_loopback_host(host) is loopback


def test_the_default_address_is_loopback_and_only_loopback_listens_without_a_token() -> None:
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


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--ws", "0.0.0.0:8765"], "exposes the stream to the network"),
        (["--ws", ":8765"], None),  # an empty host is the default loopback one: no error about exposure
        (["--ws", "0.0.0.0:8765", "--token", "tooshort"], "at least 16"),
        (["--token", TOKEN], "give --ws"),
    ],
    ids=["all-interfaces", "empty-host-is-loopback", "weak-token", "token-without-ws"],
)
def test_cli_refuses_exposure_before_opening_anything(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    extra: list[str],
    needle: str | None,
) -> None:
    monkeypatch.delenv("GESTURECAST_TOKEN", raising=False)
    model = tmp_path / "absent.pt"  # the address checks come first, so this model is never opened
    assert main(["stream", "--model", str(model), "--wav", str(tmp_path / "a.wav"), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    if needle is None:
        assert "absent.pt" in err and "token" not in err
    else:
        assert needle in err and "absent.pt" not in err


def test_cli_token_can_come_from_the_environment(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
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


def test_refused_client_gets_no_frames_and_others_keep_streaming(
    token_server: WebSocketServer, info: StreamInfo
) -> None:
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


@pytest.mark.parametrize(
    "origin, host, allowed, ok",
    [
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
    ],
)
def test_origin_rule(origin: str | None, host: str, allowed: tuple[str, ...], ok: bool) -> None:
    assert origin_allowed(origin, host, allowed) is ok


@pytest.mark.parametrize(
    "header, host",
    [
        ("127.0.0.1:8765", "127.0.0.1"),
        ("LocalHost:80", "localhost"),
        ("[::1]:8765", "::1"),
        ("[::1]", "::1"),
        ("example.com", "example.com"),
        ("::1", "::1"),
    ],
)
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


@pytest.mark.parametrize(
    "path",
    [
        "/..%2Fsecret.txt",
        "/js/%2e%2e/%2e%2e/secret.txt",
        "/.%2e/secret.txt",
        "/%2e./secret.txt",
        "/js/..%252f..%252fsecret.txt",
        "/%25252e%25252e/secret.txt",
        "/%c0%ae%c0%ae/secret.txt",
        "/%e0%80%ae%e0%80%ae/secret.txt",
        "/%ef%bc%8e%ef%bc%8e/secret.txt",
        "/js/..;/..;/secret.txt",
        "/js/up/secret.txt",
        "/js/up",
        "//secret.txt",
        "/js//../../secret.txt",
        "/..\\secret.txt",
        "/js/app.js%00.html",
        "/%2fetc/passwd",
        "/js/app.js/..%2f..%2f..%2fsecret.txt",
        "http://127.0.0.1/../secret.txt",
        "/....//secret.txt",
        "/js/./../../secret.txt",
    ],
)
def test_static_serving_cannot_escape_the_viewer_folder(viewer: WebSocketServer, path: str) -> None:
    status, body = raw_get(viewer.port, path)
    assert b"SECRET" not in body, (status, body)
    assert status in (400, 404) or body == b"<title>viewer</title>", (status, body)  # "//x" names the host x


def test_static_serving_still_serves_the_viewer(viewer: WebSocketServer) -> None:
    assert raw_get(viewer.port, "/") == (200, b"<title>viewer</title>")
    assert raw_get(viewer.port, "/js/app.js?x=../../secret.txt") == (200, b"// app")
    assert raw_get(viewer.port, "/js/%61pp.js") == (200, b"// app")
