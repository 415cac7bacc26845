"""The OSC control input (`gesturecast stream --control-osc [HOST:]PORT`): live controls from TouchOSC, a Stream
Deck plugin or any OSC sender, as UDP datagrams decoded with the project's own codec.

    /gesturecast/style s        a style of the stream (one of the WebSocket hello's styles)
    /gesturecast/energy f       0..MAX_ENERGY (i is accepted too)
    /gesturecast/mouth_gain f   0..MAX_MOUTH_GAIN (i is accepted too)
    /gesturecast/gaze ff        x, y in -MAX_GAZE..MAX_GAZE: the point the eyes hold (i is accepted for either)

The socket is non-blocking and read by the frame loop itself (`poll`, between audio blocks): at most
MAX_DATAGRAMS_PER_POLL datagrams per call, into one preallocated buffer, and of each control only the latest value
is kept, so a fader flooding the port costs a bounded amount of work and never delays a frame. A malformed datagram,
an unknown address or a value out of range is dropped and logged at most LOG_LINES times per LOG_INTERVAL_S.
"""

from __future__ import annotations

import errno
import logging
import math
import socket

from gesturecast.model.core.errors import GesturecastError
from gesturecast.stream.wire.log_limit import RateLimitedLog
from gesturecast.stream.wire.osc_codec import OscDecodeError, OscMessage, decode_packet, iter_messages
from gesturecast.stream.wire.ws_protocol import (
    MAX_ENERGY,
    MAX_GAZE,
    MAX_MOUTH_GAIN,
    MAX_NAME_LENGTH,
    Control,
    EnergyControl,
    GazeControl,
    MouthGainControl,
    StyleControl,
)

log = logging.getLogger(__name__)

STYLE_ADDRESS = "/gesturecast/style"
ENERGY_ADDRESS = "/gesturecast/energy"
MOUTH_GAIN_ADDRESS = "/gesturecast/mouth_gain"
GAZE_ADDRESS = "/gesturecast/gaze"
#: Datagrams read per `poll` at most (the rest wait in the socket buffer for the next call).
MAX_DATAGRAMS_PER_POLL = 64
#: Bytes read of a datagram; a longer one is cut off, fails to decode and is dropped.
MAX_DATAGRAM_BYTES = 1500
#: Messages of one datagram (a bundle) looked at, at most.
MAX_MESSAGES = 16
LOG_LINES = 10
LOG_INTERVAL_S = 10.0
_RANGES = {ENERGY_ADDRESS: MAX_ENERGY, MOUTH_GAIN_ADDRESS: MAX_MOUTH_GAIN}


class OscControlListener:
    """Listens for control messages on UDP `host`:`port` (0: any free port, see `port`); `styles` are the names a
    style control may give. `poll` returns the controls that came since the last call."""

    def __init__(self, host: str, port: int, styles: tuple[str, ...]) -> None:
        self._styles = frozenset(styles)
        self._buffer = bytearray(MAX_DATAGRAM_BYTES)
        self._log = RateLimitedLog(log, LOG_LINES, LOG_INTERVAL_S)
        self.accepted = self.rejected = 0
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._socket = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self._socket.bind((host, port))
        except OSError as exc:
            self._socket.close()
            reason = "the port is in use" if exc.errno == errno.EADDRINUSE else exc.strerror or str(exc)
            raise GesturecastError(f"--control-osc: cannot listen on udp://{host}:{port}: {reason}") from None
        self._socket.setblocking(False)
        self.host, self.port = host, self._socket.getsockname()[1]

    def poll(self) -> list[Control]:
        """The controls of the datagrams waiting now (at most MAX_DATAGRAMS_PER_POLL), the latest of each kind;
        never blocks."""
        latest: dict[type, Control] = {}
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                size, sender = self._socket.recvfrom_into(self._buffer)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:  # an ICMP error reported on the socket: nothing to read
                self._log.warning("OSC control input: %s", exc)
                break
            for control in self._decode(bytes(self._buffer[:size]), sender):
                latest.pop(type(control), None)
                latest[type(control)] = control
        return list(latest.values())

    def _decode(self, data: bytes, sender: tuple) -> list[Control]:
        """The controls of one datagram; a malformed one, or any bad message in it, is logged and counted."""
        try:
            messages = list(iter_messages(decode_packet(data)))
            if len(messages) > MAX_MESSAGES:
                raise OscDecodeError(f"a bundle of over {MAX_MESSAGES} messages")
            controls = [_control(message, self._styles) for message in messages]
        except (OscDecodeError, UnicodeDecodeError, RecursionError, ValueError) as exc:
            self.rejected += 1
            self._log.warning("ignored OSC control datagram from %s: %s", sender[0], exc)
            return []
        self.accepted += len(controls)
        return controls

    def close(self) -> None:
        """Stop listening (idempotent)."""
        self._socket.close()
        self._log.flush()


def _control(message: OscMessage, styles: frozenset[str]) -> Control:
    """The control one message asks for, or ValueError saying what is wrong with it."""
    if message.address == STYLE_ADDRESS:
        if message.typetags != "s":
            raise ValueError(f"{STYLE_ADDRESS} takes one string, got type tags {message.typetags!r}")
        name = message.args[0]
        if len(name) > MAX_NAME_LENGTH or name not in styles:
            raise ValueError("unknown style: name one of the stream's styles")
        return StyleControl(name)
    if message.address in _RANGES:
        high = _RANGES[message.address]
        if message.typetags not in ("f", "i"):
            raise ValueError(f"{message.address} takes one number (f or i), got type tags {message.typetags!r}")
        value = float(message.args[0])
        if not (math.isfinite(value) and 0.0 <= value <= high):
            raise ValueError(f"{message.address} must be a number in [0, {high:g}], got {value:g}")
        return EnergyControl(value) if message.address == ENERGY_ADDRESS else MouthGainControl(value)
    if message.address == GAZE_ADDRESS:
        if len(message.typetags) != 2 or not set(message.typetags) <= {"f", "i"}:
            raise ValueError(f"{GAZE_ADDRESS} takes two numbers x, y (f or i), got type tags {message.typetags!r}")
        x, y = (float(arg) for arg in message.args)
        if not all(math.isfinite(v) and -MAX_GAZE <= v <= MAX_GAZE for v in (x, y)):
            raise ValueError(
                f"{GAZE_ADDRESS} x and y must be numbers in [-{MAX_GAZE:g}, {MAX_GAZE:g}], got {x:g}, {y:g}"
            )
        return GazeControl(x, y)
    raise ValueError(f"unknown address {message.address[:64]!r}")
