"""Addresses: one owner of the default host and ports, and HOST:PORT parsing with the defaults filled in."""

from __future__ import annotations

import inspect

import pytest

from gesturecast.model.core.errors import GesturecastError
from gesturecast.stream.wire.addresses import DEFAULT_HOST, DEFAULT_PORTS, OSC_PORT, VMC_PORT, WS_PORT, parse_hostport
from gesturecast.stream.wire.vmc_publisher import VmcPublisher
from gesturecast.stream.wire.ws_server import WebSocketServer


@pytest.mark.parametrize(
    "text, expected",
    [
        ("", ("127.0.0.1", 9000)),
        ("9001", ("127.0.0.1", 9001)),
        (":9001", ("127.0.0.1", 9001)),
        ("studio.local", ("studio.local", 9000)),
        ("192.168.1.20:39540", ("192.168.1.20", 39540)),
        ("[::1]:8000", ("::1", 8000)),
        ("[::1]", ("::1", 9000)),
        ("::1", ("::1", 9000)),
    ],
)
def test_parse_hostport(text: str, expected: tuple[str, int]) -> None:
    assert parse_hostport(text, "127.0.0.1", 9000) == expected


@pytest.mark.parametrize(
    "text, reason",
    [
        ("host:http", "not a number"),
        ("host:0", "outside"),
        ("host:70000", "outside"),
        ("[::1", "IPv6"),
        ("[::1]x", "IPv6"),
    ],
)
def test_parse_hostport_errors(text: str, reason: str) -> None:
    with pytest.raises(GesturecastError, match=reason):
        parse_hostport(text, "127.0.0.1", 9000)


def test_the_defaults_are_the_documented_ones_and_the_publishers_use_them() -> None:
    assert (DEFAULT_HOST, OSC_PORT, VMC_PORT, WS_PORT) == ("127.0.0.1", 9000, 39539, 8765)
    assert DEFAULT_PORTS == {"osc": 9000, "vmc": 39539, "ws": 8765}
    assert inspect.signature(VmcPublisher).parameters["port"].default == VMC_PORT
    server = inspect.signature(WebSocketServer).parameters
    assert (server["host"].default, server["port"].default) == (DEFAULT_HOST, WS_PORT)
