"""WebSocket server in its own asyncio thread: hello + one binary message per frame to every client (GCF2 frames,
with the face, to a client that connected with `?face=1`; GCF3 frames, with the fingers, to one that connected with
`?fingers=1`, and the face too when it also asked for that: ws_protocol.py).

The frame loop is not async: `publish()` encodes a frame once and hands the bytes to the server's loop.
A client whose write buffer is over `buffer_limit` skips frames (the latest frame wins), so a client that
never reads neither delays the others nor grows the server's memory. Plain HTTP GETs on the same port are
served from `static_dir` (the browser viewer), refusing anything outside it.

Access: the server listens on loopback unless given a token; with a token, a WebSocket client must
present it (`?token=` or `Authorization: Bearer`) or is refused with 401/403 before the handshake
completes. Browsers are held to the same origin (a page served by this server) and, on loopback, to
a loopback Host header (no DNS rebinding). Control messages are rate-limited per client, and at most
`max_clients` connect at once (later ones get 503 until one leaves). A style or blend control must name one of
the hello's styles; any other name, and a malformed control or a value out of its range, is refused with an error
message to that client alone (the first few of each client's refusals), never passed on.
Given an audio sink, the path /audio takes an agent's speech as PCM (ws_audio.py), with the same access rules.
"""

from __future__ import annotations

import asyncio
import errno
import hmac
import logging
import socket
import threading
import time
import urllib.parse
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field, replace
from http import HTTPStatus
from pathlib import Path

from websockets.asyncio.server import Server, ServerConnection, broadcast, serve
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

from gesturecast.model.core.errors import GesturecastError
from gesturecast.stream.wire.addresses import DEFAULT_HOST, WS_PORT
from gesturecast.stream.wire.frame import Frame, StreamInfo
from gesturecast.stream.wire.log_limit import RateLimitedLog
from gesturecast.stream.wire.ws_access import (
    check_exposure,
    http_response,
    is_loopback_host,
    origin_allowed,
    presented_token,
    split_host_header,
    static_response,
)
from gesturecast.stream.wire.ws_audio import AUDIO_PATH, AudioInput, AudioSink, refuse_audio
from gesturecast.stream.wire.ws_protocol import (
    BlendControl,
    Control,
    ProtocolError,
    StyleControl,
    encode_frame,
    error_message,
    face_frame,
    fingers_frame,
    hello_message,
    parse_control,
    style_message,
)

BUFFER_LIMIT = 64 * 1024  # bytes waiting in a client's transport above which its frames are skipped
KERNEL_SEND_BUFFER = 64 * 1024  # SO_SNDBUF per client: without it Linux autotunes up to 4 MB of stale frames
MAX_MESSAGE = 64 * 1024  # larger client messages close that connection (websockets' max_size)
MAX_CLIENTS = 64  # further connection attempts are refused with 503 until a client leaves
LOGGED_REJECTIONS = 10  # per client; later rejected control messages are only counted
START_TIMEOUT = 10.0
CONTROL_RATE = 20.0  # control messages per second and client; the excess is ignored and counted
SINGLE_HEADERS = ("Host", "Origin", "Upgrade", "Authorization")  # a request repeating one is refused with 400
LOGGED_REFUSALS, REFUSAL_LOG_INTERVAL = 10, 10.0  # refused handshakes logged per interval (s); the rest counted

log = logging.getLogger(__name__)

#: What a client gets besides the body, as it asked and the stream allows: (the face, the fingers).
Variant = tuple[bool, bool]


@dataclass
class ClientStats:
    """Counters of one connected client."""

    address: str
    frames_sent: int = 0
    frames_skipped: int = 0
    max_buffered: int = 0  # the largest write buffer seen for this client, bytes
    controls_accepted: int = 0
    controls_rejected: int = 0
    controls_limited: int = 0  # over the rate limit: ignored without being parsed


@dataclass
class ServerStats:
    """A snapshot of the server's counters."""

    clients: int
    frames_published: int
    frames_coalesced: int  # frames replaced by a newer one before the server loop could send them
    refused: dict[int, int] = field(default_factory=dict)  # WebSocket handshakes refused, by HTTP status
    styles_refused: int = 0  # style and blend controls naming no style of the stream, over all clients
    per_client: list[ClientStats] = field(default_factory=list)


class RateLimit:
    """Token bucket: at most `burst` messages at once, refilled at `rate` per second."""

    def __init__(self, rate: float, burst: float | None = None) -> None:
        self.rate = float(rate)
        self.burst = float(burst if burst is not None else max(1.0, rate))
        self._tokens = self.burst
        self._last: float | None = None

    def allow(self, now: float | None = None) -> bool:
        """Take one token if there is one; False means the message is over the limit."""
        now = time.monotonic() if now is None else now
        if self._last is not None:
            self._tokens = min(self.burst, self._tokens + max(0.0, now - self._last) * self.rate)
        self._last = now
        if self._tokens < 1.0:
            return False
        self._tokens -= 1.0
        return True


@dataclass
class _Client:
    """A connection that has received the hello, with its counters."""

    connection: ServerConnection
    stats: ClientStats
    limit: RateLimit
    variant: Variant = (False, False)  # ?face=1 and ?fingers=1 (where the stream has them): see ws_protocol.py


class WebSocketServer:
    """Streams frames to WebSocket clients from a background thread; see the module docstring."""

    def __init__(
        self,
        host: str = DEFAULT_HOST,
        port: int = WS_PORT,
        *,
        info: StreamInfo,
        static_dir: Path | None = None,
        on_control: Callable[[Control], None] | None = None,
        buffer_limit: int = BUFFER_LIMIT,
        token: str | None = None,
        allowed_origins: tuple[str, ...] = (),
        control_rate: float = CONTROL_RATE,
        max_clients: int = MAX_CLIENTS,
        audio: AudioSink | None = None,
        audio_realtime: bool = True,
    ) -> None:
        """`on_control` runs in the server thread for every valid control message: keep it short, thread-safe.
        A host other than loopback requires `token`; `allowed_origins` adds browser origins (e.g. a dev server);
        at most `max_clients` are connected at once (each costs a send buffer and a share of every frame);
        `audio`: where PCM sent on /audio goes (None: that path is refused), played in real time unless not
        `audio_realtime` (only said in the audio client's ready message)."""
        check_exposure(host, token)
        self.host = host
        self.port = port
        self._token = token
        self._allowed_origins = tuple(allowed_origins)
        self._control_rate = float(control_rate)
        self._max_clients = int(max_clients)
        self._refused: dict[int, int] = {}
        self._refusal_log = RateLimitedLog(log, LOGGED_REFUSALS, REFUSAL_LOG_INTERVAL)
        self._has = (bool(info.face), bool(info.fingers))
        self._hellos: dict[Variant, str] = {
            (face, fingers): hello_message(info, face, fingers)
            for face in {False, self._has[0]}
            for fingers in {False, self._has[1]}
        }
        self._styles = frozenset(info.styles)  # the only names a style or blend control may give
        self._styles_refused = 0
        self._static_dir = Path(static_dir) if static_dir is not None else None
        self._on_control = on_control
        self._buffer_limit = buffer_limit
        self._clients: dict[int, _Client] = {}
        self._lock = threading.Lock()
        self._pending: tuple[dict[Variant, bytes], str] | None = None
        self._scheduled = False
        self._published = 0
        self._coalesced = 0
        self._style = ""
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._stopping: asyncio.Event | None = None
        self.audio = AudioInput(audio, realtime=audio_realtime) if audio is not None else None

    def start(self) -> None:
        """Listen and serve in a background thread; raises GesturecastError when the address is unusable."""
        if self._thread is not None:
            return
        ready: Future[int] = Future()
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._run, args=(ready,), name="gesturecast-websocket", daemon=True)
        self._thread.start()
        try:
            self.port = ready.result(timeout=START_TIMEOUT)
        except OSError as exc:
            self._join()
            reason = "address in use" if exc.errno == errno.EADDRINUSE else (exc.strerror or str(exc))
            raise GesturecastError(f"cannot listen on {self.host}:{self.port}: {reason}") from None

    def stop(self) -> None:
        """Close every connection and the listening socket, then end the thread (idempotent)."""
        if self._loop is not None and self._stopping is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(self._stopping.set)
        self._join()

    def close(self) -> None:
        """The publisher interface's name for `stop()`."""
        self.stop()

    def publish(self, frame: Frame) -> None:
        """Encode `frame` once and queue it for every client; called from the frame thread, never blocks."""
        loop = self._loop
        if loop is None or self._stopping is None:
            return
        data = encode_frame(frame)
        frames = {variant: _variant_frame(data, frame, variant) for variant in self._hellos}
        with self._lock:
            self._published += 1
            if self._pending is not None:
                self._coalesced += 1
            self._pending = (frames, frame.style)
            schedule, self._scheduled = not self._scheduled, True
        if schedule:
            try:
                loop.call_soon_threadsafe(self._flush)
            except RuntimeError:  # stop() closed the loop meanwhile: the frame has nowhere to go
                pass

    @property
    def stats(self) -> ServerStats:
        """A snapshot of the counters (clients connected now, frames sent and skipped per client)."""
        clients = list(self._clients.values())
        return ServerStats(
            clients=len(clients),
            frames_published=self._published,
            frames_coalesced=self._coalesced,
            refused=dict(self._refused),
            styles_refused=self._styles_refused,
            per_client=[replace(client.stats) for client in clients],
        )

    def __enter__(self) -> WebSocketServer:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    def _join(self) -> None:
        """Wait for the server thread and release its loop."""
        if self._thread is not None:
            self._thread.join()
        if self._loop is not None and not self._loop.is_closed():
            self._loop.close()
        self._thread = self._loop = self._stopping = None

    def _run(self, ready: Future[int]) -> None:
        """Body of the server thread."""
        assert self._loop is not None
        asyncio.set_event_loop(self._loop)
        self._loop.run_until_complete(self._serve(ready))

    async def _serve(self, ready: Future[int]) -> None:
        """Listen until stop() is called, then close connections (aborting stuck ones) and the socket."""
        self._stopping = asyncio.Event()
        try:
            server = await serve(
                self._handle,
                self.host,
                self.port,
                process_request=self._process_request,
                compression=None,
                max_size=MAX_MESSAGE,
                close_timeout=1.0,
            )
        except OSError as exc:
            ready.set_exception(exc)
            return
        ready.set_result(_bound_port(server, self.port))
        await self._stopping.wait()
        for client in list(self._clients.values()):
            if client.connection.transport.get_write_buffer_size() > self._buffer_limit:
                client.connection.transport.abort()
        server.close()
        await server.wait_closed()
        self._refusal_log.flush()

    def _process_request(self, connection: ServerConnection, request: Request) -> Response | None:
        """Let permitted WebSocket upgrades through; answer any other GET with a static file or an error. Refusals
        are counted and logged (at most LOGGED_REFUSALS lines per REFUSAL_LOG_INTERVAL: clients can cause them)."""
        repeated = next((name for name in SINGLE_HEADERS if len(request.headers.get_all(name)) > 1), None)
        if repeated is not None:
            refusal: tuple[HTTPStatus, str] | None = (HTTPStatus.BAD_REQUEST, f"more than one {repeated} header")
        elif request.headers.get("Upgrade", "").lower() != "websocket":
            return static_response(self._static_dir, request.path)
        else:
            refusal = self._refusal(request)
        if refusal is None:
            return None
        status, reason = refusal
        self._refused[status.value] = self._refused.get(status.value, 0) + 1
        self._refusal_log.warning("refused WebSocket client %s: %s", _peer(connection), reason)
        response = http_response(status, f"gesturecast: {reason}\n".encode(), "text/plain; charset=utf-8")
        if status == HTTPStatus.UNAUTHORIZED:
            response.headers["WWW-Authenticate"] = 'Bearer realm="gesturecast"'
        return response

    def _refusal(self, request: Request) -> tuple[HTTPStatus, str] | None:
        """Why a WebSocket upgrade is refused (status and reason), or None to accept it."""
        host_header = request.headers.get("Host", "")
        if is_loopback_host(self.host) and not is_loopback_host(split_host_header(host_header)):
            return HTTPStatus.FORBIDDEN, f"Host {host_header!r} is not this machine's loopback address"
        if not origin_allowed(request.headers.get("Origin"), host_header, self._allowed_origins):
            return HTTPStatus.FORBIDDEN, f"Origin {request.headers.get('Origin')!r} is not allowed"
        if self._token is None:
            return self._capacity_refusal()
        token = presented_token(request)
        if token is None:
            return HTTPStatus.UNAUTHORIZED, "a token is required (?token=... or Authorization: Bearer ...)"
        if not hmac.compare_digest(token.encode("utf-8", "surrogatepass"), self._token.encode()):
            return HTTPStatus.FORBIDDEN, "wrong token"
        return self._capacity_refusal()

    def _capacity_refusal(self) -> tuple[HTTPStatus, str] | None:
        """Refuse a permitted client while `max_clients` are connected."""
        if len(self._clients) >= self._max_clients:
            return (
                HTTPStatus.SERVICE_UNAVAILABLE,
                f"{self._max_clients} clients are connected, the most this server takes",
            )
        return None

    async def _handle(self, connection: ServerConnection) -> None:
        """One client: send the hello (and current style), then read control messages until it leaves."""
        if urllib.parse.urlsplit(connection.request.path).path == AUDIO_PATH:
            await (self.audio.handle(connection) if self.audio is not None else refuse_audio(connection))
            return
        client = _Client(connection, ClientStats(address=_peer(connection)), RateLimit(self._control_rate))
        query = urllib.parse.parse_qs(urllib.parse.urlsplit(connection.request.path).query)
        client.variant = (self._has[0] and query.get("face") == ["1"], self._has[1] and query.get("fingers") == ["1"])
        _limit_send_buffer(connection)
        try:
            await connection.send(self._hellos[client.variant])
            if self._style:
                await connection.send(style_message(self._style))
            self._clients[id(client)] = client
            async for message in connection:
                self._receive(client, message)
        except ConnectionClosed:
            pass
        finally:
            self._clients.pop(id(client), None)

    def _receive(self, client: _Client, message: str | bytes) -> None:
        """Validate one control message and pass it on; a bad or excess one is logged (a few times) and ignored."""
        if not client.limit.allow():
            client.stats.controls_limited += 1
            if client.stats.controls_limited == 1:
                log.warning(
                    "%s sends over %g control messages/s: ignoring the excess", client.stats.address, self._control_rate
                )
            return
        try:
            control = parse_control(message)
        except ProtocolError as exc:
            client.stats.controls_rejected += 1
            if client.stats.controls_rejected <= LOGGED_REJECTIONS:  # a flood is logged and answered a few times
                log.warning("ignored control message from %s: %s", client.stats.address, exc)
                self._tell(client, f"refused control: {exc}")
            return
        if control is None or self._on_control is None:
            return
        if isinstance(control, (StyleControl, BlendControl)) and control.name not in self._styles:
            client.stats.controls_rejected += 1
            self._styles_refused += 1
            if client.stats.controls_rejected <= LOGGED_REJECTIONS:  # a flood of bad names is answered a few times
                self._tell(client, "unknown style: name one of the hello's styles")
            return
        client.stats.controls_accepted += 1
        try:
            self._on_control(control)
        except Exception as exc:  # a failing handler must not end the connection or the server
            log.error("control handler failed on %s: %s", control, exc)

    def _tell(self, client: _Client, text: str) -> None:
        """An error message to this client alone, unless its write buffer is full (it is not reading)."""
        if client.connection.transport.get_write_buffer_size() <= self._buffer_limit:
            broadcast([client.connection], error_message(text))

    def _flush(self) -> None:
        """In the server loop: send the latest frame to every client whose write buffer has room."""
        with self._lock:
            pending, self._pending, self._scheduled = self._pending, None, False
        if pending is None:
            return
        frames, style = pending
        clients = list(self._clients.values())
        if style != self._style:
            self._style = style
            broadcast([client.connection for client in clients], style_message(style))
        ready: dict[Variant, list[ServerConnection]] = {}
        for client in clients:
            buffered = client.connection.transport.get_write_buffer_size()
            client.stats.max_buffered = max(client.stats.max_buffered, buffered)
            if buffered > self._buffer_limit:
                client.stats.frames_skipped += 1
            else:
                client.stats.frames_sent += 1
                ready.setdefault(client.variant, []).append(client.connection)
        for variant, connections in ready.items():
            broadcast(connections, frames[variant])


def _variant_frame(data: bytes, frame: Frame, variant: Variant) -> bytes:
    """The frame a client of `variant` gets, from the encoded GCF1 frame `data` of `frame`."""
    face, fingers = variant
    if fingers:
        return fingers_frame(data, frame.face if face else None, frame.finger_rotations)
    return face_frame(data, frame.face) if face else data


def _bound_port(server: Server, requested: int) -> int:
    """The port actually listened on (differs from `requested` when it was 0)."""
    sockets = list(server.sockets)
    return int(sockets[0].getsockname()[1]) if sockets else requested


def _limit_send_buffer(connection: ServerConnection) -> None:
    """Cap the kernel's send buffer for this client, so a slow reader is detected within about a second."""
    sock = connection.transport.get_extra_info("socket")
    if sock is not None:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, KERNEL_SEND_BUFFER)


def _peer(connection: ServerConnection) -> str:
    """The client's address as HOST:PORT, for logs and stats."""
    address = connection.remote_address
    return f"{address[0]}:{address[1]}" if address else "?"
