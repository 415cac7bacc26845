"""Clients cannot flood the server's log: a handshake repeating a header the server reads is a 400 and one log line
(not a 500 and a traceback), and refused handshakes are logged at most LOGGED_REFUSALS times per interval, the rest
summed up in one "suppressed" line. Real raw sockets on 127.0.0.1."""

from __future__ import annotations

import logging
import socket

import pytest

from gesturecast.stream.wire.log_limit import RateLimitedLog
from gesturecast.stream.wire.ws_server import LOGGED_REFUSALS, WebSocketServer
from helpers.osc import synthetic_info

TOKEN = "a-token-of-sixteen-or-more"
HANDSHAKE = [
    "Host: 127.0.0.1",
    "Upgrade: websocket",
    "Connection: Upgrade",
    "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==",
    "Sec-WebSocket-Version: 13",
]


def _status(port: int, headers: list[str], path: str = "") -> str:
    """Send one raw handshake (`headers` in place of the usual ones of their names) and return the status line."""
    names = {header.split(":")[0] for header in headers}
    lines = [f"GET /{path} HTTP/1.1", *(h for h in HANDSHAKE if h.split(":")[0] not in names), *headers]
    with socket.create_connection(("127.0.0.1", port), timeout=5) as sock:
        sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        data = b""
        while b"\r\n" not in data:
            chunk = sock.recv(4096)
            if not chunk:
                break
            data += chunk
    return data.split(b"\r\n", 1)[0].decode()


def _server_lines(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == "gesturecast.stream.wire.ws_server"]


@pytest.mark.parametrize(
    "header", ["Origin: http://127.0.0.1", "Host: 127.0.0.1", "Upgrade: websocket", f"Authorization: Bearer {TOKEN}"]
)
def test_a_repeated_header_is_a_400_and_one_log_line(header: str, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO)
    with WebSocketServer("127.0.0.1", 0, info=synthetic_info(), token=TOKEN) as server:
        status = _status(server.port, [header, header], path=f"?token={TOKEN}")
        accepted = _status(server.port, [header], path=f"?token={TOKEN}")
        refused = server.stats.refused
    name = header.split(":")[0]
    assert status == "HTTP/1.1 400 Bad Request" and accepted == "HTTP/1.1 101 Switching Protocols"
    assert refused == {400: 1}
    assert [line.split(": ", 1)[1] for line in _server_lines(caplog)] == [f"more than one {name} header"]
    assert not [r for r in caplog.records if r.exc_info or r.levelno >= logging.ERROR]  # no traceback anywhere


def test_three_hundred_refused_clients_log_a_bounded_number_of_lines(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING)
    with WebSocketServer("127.0.0.1", 0, info=synthetic_info()) as server:
        statuses = {_status(server.port, ["Origin: http://evil.example"]) for _ in range(300)}
        refused = server.stats.refused
    assert statuses == {"HTTP/1.1 403 Forbidden"} and refused == {403: 300}
    lines = _server_lines(caplog)
    assert len(lines) == LOGGED_REFUSALS + 1, lines
    assert all("Origin 'http://evil.example' is not allowed" in line for line in lines[:-1])
    assert lines[-1].startswith(f"suppressed {300 - LOGGED_REFUSALS} similar messages")


def test_the_quota_starts_again_each_interval_after_a_summary(caplog: pytest.LogCaptureFixture) -> None:
    now = [0.0]
    limited = RateLimitedLog(logging.getLogger("flood"), lines=2, interval=10.0, clock=lambda: now[0])
    caplog.set_level(logging.WARNING, logger="flood")
    for k in range(5):
        limited.warning("message %d", k)
    now[0] = 10.0
    limited.warning("later")
    limited.flush()
    assert [r.getMessage() for r in caplog.records] == [
        "message 0",
        "message 1",
        "suppressed 3 similar messages (at most 2 are logged per 10 s)",
        "later",
    ]
