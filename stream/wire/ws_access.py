"""The HTTP side of the WebSocket server, without I/O: who may connect (loopback, token, Origin and Host checks)
and the static viewer files a plain GET is answered with."""

from __future__ import annotations

import email.utils
import ipaddress
import mimetypes
import urllib.parse
from http import HTTPStatus
from pathlib import Path

from websockets.datastructures import Headers
from websockets.http11 import Request, Response

from gesturecast.model.core.errors import GesturecastError
from gesturecast.stream.wire.addresses import DEFAULT_HOST

MIN_TOKEN_LENGTH = 16
LOOPBACK_NAMES = ("localhost",)


def is_loopback_host(host: str) -> bool:
    """True when `host` (a name or an address literal) can only mean this machine: "localhost" or 127/8, ::1."""
    name = host.strip().strip("[]").rstrip(".").lower()
    if name in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


def check_exposure(host: str, token: str | None) -> None:
    """Refuse to listen beyond loopback without a token, and refuse a token too weak to protect anything."""
    if token is not None and (
        len(token) < MIN_TOKEN_LENGTH or not token.isascii() or not token.isprintable() or " " in token
    ):
        raise GesturecastError(
            f"--token must be at least {MIN_TOKEN_LENGTH} printable ASCII characters without "
            "spaces (e.g. python -c 'import secrets; print(secrets.token_urlsafe())')"
        )
    if token is None and not is_loopback_host(host):
        raise GesturecastError(
            f"listening on {host or 'all interfaces'} exposes the stream to the network: "
            "give --token SECRET (clients send it as ?token=SECRET or 'Authorization: Bearer "
            f"SECRET'), or listen on {DEFAULT_HOST}"
        )


def presented_token(request: Request) -> str | None:
    """The token a client presents: `Authorization: Bearer T`, else the `token` query parameter."""
    scheme, _, value = request.headers.get("Authorization", "").partition(" ")
    if scheme.lower() == "bearer" and value.strip():
        return value.strip()
    values = urllib.parse.parse_qs(urllib.parse.urlsplit(request.path).query).get("token")
    return values[0] if values else None


def split_host_header(value: str) -> str:
    """The host name of a Host header value ("name:port", "[v6]:port" or "name"), lower-case."""
    value = value.strip().lower()
    if value.startswith("["):
        return value[1 : value.find("]")] if "]" in value else value
    return value.rpartition(":")[0] if value.count(":") == 1 else value


def origin_allowed(origin: str | None, host_header: str, allowed: tuple[str, ...] = ()) -> bool:
    """Browsers send Origin: allow none (native clients), the server's own origin, or one listed in `allowed`."""
    if origin is None:
        return True
    origin = origin.strip().lower().rstrip("/")
    if origin in (o.lower().rstrip("/") for o in allowed):
        return True
    host = host_header.strip().lower()
    return bool(host) and origin in (f"http://{host}", f"https://{host}")


def resolve_static(root: Path, request_path: str) -> Path | None:
    """The file under `root` that a GET for `request_path` names, or None (missing, hidden or outside root)."""
    try:
        decoded = urllib.parse.unquote(urllib.parse.urlsplit(request_path).path, errors="strict")
    except (UnicodeDecodeError, ValueError):
        return None
    if any(bad in decoded for bad in ("\\", "\x00", "%")):
        return None  # a backslash, a NUL or a second layer of %-encoding
    parts = [part for part in decoded.split("/") if part]
    if any(part.startswith(".") for part in parts):
        return None  # "..", "." and hidden files
    try:
        base = root.resolve(strict=True)
        candidate = base.joinpath(*parts).resolve(strict=True)
        if candidate.is_dir():
            candidate = (candidate / "index.html").resolve(strict=True)
    except (OSError, RuntimeError):
        return None
    if not candidate.is_relative_to(base) or not candidate.is_file():
        return None  # a symbolic link pointing out of root
    return candidate


def http_response(status: HTTPStatus, body: bytes, content_type: str) -> Response:
    """A complete HTTP/1.1 response that closes the connection."""
    headers = Headers(
        [
            ("Date", email.utils.formatdate(usegmt=True)),
            ("Connection", "close"),
            ("Content-Length", str(len(body))),
            ("Content-Type", content_type),
            ("Cache-Control", "no-cache"),
            ("X-Content-Type-Options", "nosniff"),
        ]
    )
    return Response(status.value, status.phrase, headers, body)


def static_response(root: Path | None, request_path: str) -> Response:
    """Serve a plain HTTP GET: the file under `root`, or 404 (426 when there are no static files)."""
    if root is None:
        return http_response(
            HTTPStatus.UPGRADE_REQUIRED, b"gesturecast: connect with a WebSocket client\n", "text/plain; charset=utf-8"
        )
    path = resolve_static(root, request_path)
    if path is None:
        return http_response(HTTPStatus.NOT_FOUND, b"not found\n", "text/plain; charset=utf-8")
    content_type = mimetypes.guess_type(path.name)[0] or "application/octet-stream"
    if content_type.startswith("text/") or content_type in ("application/javascript", "application/json"):
        content_type += "; charset=utf-8"
    return http_response(HTTPStatus.OK, path.read_bytes(), content_type)
