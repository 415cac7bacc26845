"""The monitor's receiving I/O: a bound UDP socket read by a thread (raw OSC, VMC) and a reconnecting WebSocket
client, each handing over (payload, arrival time) pairs stamped on the monotonic clock as they are read."""

from __future__ import annotations

import collections
import contextlib
import socket
import threading
import time
from typing import Protocol

from gesturecast.model.core.errors import GesturecastError
from gesturecast.stream.wire.addresses import DEFAULT_HOST, WS_PORT, parse_hostport

RECEIVE_BUFFER = 4 * 1024 * 1024
BATCH = 1024  # at most this many WebSocket messages per receive() call, so the status line keeps its pace


class UdpReceiver:
    """A bound UDP socket whose datagrams a thread stamps (monotonic) and queues, so decoding never delays them."""

    def __init__(self, host: str, port: int) -> None:
        try:
            family, _, _, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
        except (socket.gaierror, UnicodeError) as exc:
            raise GesturecastError(f"cannot resolve host {host!r}: {exc}") from exc
        self._socket = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self._socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
            self._socket.bind(address)
        except OSError as exc:
            self._socket.close()
            raise GesturecastError(f"cannot listen on udp://{host}:{port}: {exc.strerror or exc}") from None
        self._socket.settimeout(0.1)
        self.host, self.port = host, self._socket.getsockname()[1]
        self.last_error = ""
        self._queue: collections.deque[tuple[bytes, float]] = collections.deque()
        self._ready = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, name="gesturecast-monitor-udp", daemon=True)
        self._thread.start()

    @property
    def address(self) -> str:
        """Where it listens, as a URL-like string."""
        return f"udp://{self.host}:{self.port}"

    def _read(self) -> None:
        """Thread: receive, stamp and queue datagrams until closed."""
        while not self._stop.is_set():
            try:
                data = self._socket.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            self._queue.append((data, time.monotonic()))
            self._ready.set()

    def receive(self, timeout: float) -> list[tuple[bytes | str, float]]:
        """Everything received so far, waiting up to `timeout` seconds for the first datagram."""
        if not self._queue:
            self._ready.wait(timeout)
        self._ready.clear()
        items = []
        while self._queue:
            items.append(self._queue.popleft())
        return items

    def close(self) -> None:
        """Stop the thread and close the socket."""
        self._stop.set()
        self._thread.join()
        self._socket.close()


def websocket_url(text: str) -> str:
    """A ws:// or wss:// URL from "ws://HOST:PORT/PATH" (as given), "HOST:PORT", "HOST" or "PORT" (default
    127.0.0.1:8765; these ask for the face, `?face=1`, which a stream without one ignores)."""
    from websockets.exceptions import InvalidURI
    from websockets.uri import parse_uri

    value = text.strip()
    if "://" not in value:
        host, port = parse_hostport(value, DEFAULT_HOST, WS_PORT)
        value = f"ws://{f'[{host}]' if ':' in host else host}:{port}/?face=1"
    try:
        parse_uri(value)
    except InvalidURI as exc:
        raise GesturecastError(f"{text!r} is not a WebSocket URL (ws://HOST:PORT/): {exc}") from None
    return value


class WsReceiver:
    """A WebSocket client that (re)connects until told to stop; messages are stamped when they are read."""

    def __init__(self, url: str) -> None:
        self.url = websocket_url(url)
        self.address = self.url
        self.connects = 0
        self.last_error = ""
        self._connection = None
        self._stack = contextlib.ExitStack()  # exits the connection's context when closed

    def receive(self, timeout: float) -> list[tuple[bytes | str, float]]:
        """Messages available now, waiting up to `timeout` seconds (connecting first when needed and timeout > 0)."""
        from websockets.exceptions import ConnectionClosed

        if self._connection is None and (timeout <= 0 or not self._connect(timeout)):
            return []
        items: list[tuple[bytes | str, float]] = []
        try:
            while len(items) < BATCH:
                message = self._connection.recv(timeout=0 if items else timeout)
                items.append((message, time.monotonic()))
        except TimeoutError:
            pass
        except ConnectionClosed:
            self.close()
            self.last_error = "the server closed the connection"
        return items

    def _connect(self, timeout: float) -> bool:
        """Try to connect once; on failure note why and wait out `timeout`."""
        from websockets.exceptions import InvalidHandshake
        from websockets.sync.client import connect

        started = time.monotonic()
        stack = contextlib.ExitStack()
        try:
            self._connection = stack.enter_context(
                connect(
                    self.url, compression=None, proxy=None, open_timeout=max(timeout, 1.0), max_size=16 * 1024 * 1024
                )
            )
        except (OSError, TimeoutError, InvalidHandshake) as exc:
            self.last_error = f"cannot connect to {self.url}: {exc}"
            time.sleep(max(0.0, timeout - (time.monotonic() - started)))
            return False
        self._stack, self.connects, self.last_error = stack, self.connects + 1, ""
        return True

    def close(self) -> None:
        """Close the connection, if any."""
        self._stack.close()
        self._connection = None


class Receiver(Protocol):
    """A source of (payload, arrival time) pairs."""

    address: str
    last_error: str

    def receive(self, timeout: float) -> list[tuple[bytes | str, float]]: ...

    def close(self) -> None: ...
