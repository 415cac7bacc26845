"""Fixtures of the wire tests."""

from __future__ import annotations

import socket
from collections.abc import Iterator

import pytest


@pytest.fixture
def sender() -> Iterator[socket.socket]:
    """A UDP socket to send test datagrams from."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        yield udp
