"""The OSC control input (`gesturecast stream --control-osc [HOST:]PORT`): live controls from TouchOSC, a Stream
Deck plugin or any OSC sender, as UDP datagrams decoded with the project's own codec.

    /gesturecast/style s        a style of the stream (one of the WebSocket hello's styles)
    /gesturecast/energy f       0..MAX_ENERGY (i is accepted too)
    /gesturecast/mouth_gain f   0..MAX_MOUTH_GAIN (i is accepted too)
    /gesturecast/gaze ff        x, y in -MAX_GAZE..MAX_GAZE: the point the eyes hold (i is accepted for either)

With many avatars (`--avatars`, OscAvatarControls) one port serves them all: `/gesturecast/avatar/NAME/energy f`
(and style, mouth_gain, gaze) reaches the avatar NAME, the plain addresses reach every avatar.

The socket is non-blocking and read by the frame loop itself (between audio blocks; for many, once a pass): at most
MAX_DATAGRAMS_PER_POLL datagrams per read, into one preallocated buffer, and of each control (of each avatar)
only the latest value is kept, so a fader flooding the port costs a bounded amount of work and never delays a
frame. A malformed datagram, an unknown address or avatar or a value out of range is dropped and logged at most
LOG_LINES times per LOG_INTERVAL_S.
"""

from __future__ import annotations

import errno
import logging
import math
import socket
from collections.abc import Iterable, Iterator
from typing import Any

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
#: The start of the addresses of one avatar's controls: AVATAR_PREFIX + NAME + "/energy" and so on.
AVATAR_PREFIX = "/gesturecast/avatar/"
#: Datagrams read per `poll` at most (the rest wait in the socket buffer for the next call).
MAX_DATAGRAMS_PER_POLL = 64
#: Bytes read of a datagram; a longer one is cut off, fails to decode and is dropped.
MAX_DATAGRAM_BYTES = 1500
#: Messages of one datagram (a bundle) looked at, at most.
MAX_MESSAGES = 16
LOG_LINES = 10
LOG_INTERVAL_S = 10.0
_RANGES = {ENERGY_ADDRESS: MAX_ENERGY, MOUTH_GAIN_ADDRESS: MAX_MOUTH_GAIN}
_PLAIN = (STYLE_ADDRESS, ENERGY_ADDRESS, MOUTH_GAIN_ADDRESS, GAZE_ADDRESS)
#: The printable ASCII characters OSC 1.0 does not allow in one part of an address (separators and patterns).
_NOT_IN_ADDRESS_PARTS = frozenset(" #*,/?[]{}")


def is_address_part(name: str) -> bool:
    """Whether `name` may be one part of an OSC address (printable ASCII without space and # * , / ? [ ] { }), so
    any sender can put it in /gesturecast/avatar/NAME/..."""
    return bool(name) and all("!" <= char <= "~" and char not in _NOT_IN_ADDRESS_PARTS for char in name)


class _ControlSocket:
    """A non-blocking UDP socket on `host`:`port` (0: any free port, see `port`) whose datagrams are read in
    bounded batches and decoded into OSC messages; bad ones are counted in `rejected` and logged, rate-limited."""

    def __init__(self, host: str, port: int) -> None:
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

    def _datagrams(self) -> Iterator[tuple[list[OscMessage], str]]:
        """The decoded messages of each datagram waiting now, at most MAX_DATAGRAMS_PER_POLL, with the sender's
        address; a malformed datagram is rejected here and never yielded. Never blocks."""
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                size, sender = self._socket.recvfrom_into(self._buffer)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # an ICMP error reported on the socket: nothing to read
                self._log.warning("OSC control input: %s", exc)
                return
            try:
                messages = list(iter_messages(decode_packet(bytes(self._buffer[:size]))))
                if len(messages) > MAX_MESSAGES:
                    raise OscDecodeError(f"a bundle of over {MAX_MESSAGES} messages")
            except (OscDecodeError, UnicodeDecodeError, RecursionError, ValueError) as exc:
                self.reject(sender[0], exc)
                continue
            yield messages, sender[0]

    def reject(self, sender: str, reason: Exception) -> None:
        """Count a dropped datagram and log why (rate-limited)."""
        self.rejected += 1
        self._log.warning("ignored OSC control datagram from %s: %s", sender, reason)

    def close(self) -> None:
        """Stop listening (idempotent)."""
        self._socket.close()
        self._log.flush()


class OscControlListener(_ControlSocket):
    """Listens for control messages on UDP `host`:`port` (0: any free port, see `port`) for one stream; `styles` are
    the names a style control may give. `poll` returns the controls that came since the last call."""

    def __init__(self, host: str, port: int, styles: tuple[str, ...]) -> None:
        super().__init__(host, port)
        self._styles = frozenset(styles)

    def poll(self) -> list[Control]:
        """The controls of the datagrams waiting now (at most MAX_DATAGRAMS_PER_POLL), the latest of each kind;
        never blocks."""
        latest: dict[type, Control] = {}
        for messages, sender in self._datagrams():
            try:
                controls = [_control(message, self._styles) for message in messages]
            except ValueError as exc:
                self.reject(sender, exc)
                continue
            self.accepted += len(controls)
            for control in controls:
                _keep_latest(latest, type(control), control)
        return list(latest.values())


class AvatarControls:
    """One avatar's controls from OscAvatarControls: the latest of each kind since the last `poll` (a ControlSource
    of its engine, which closes it when the avatar leaves)."""

    def __init__(self, owner: OscAvatarControls, name: str, styles: Iterable[str]) -> None:
        self.name, self.styles = name, frozenset(styles)
        self._owner = owner
        self._latest: dict[type, Control] = {}

    def put(self, control: Control) -> None:
        """Keep `control`, replacing an earlier one of its kind."""
        _keep_latest(self._latest, type(control), control)

    def poll(self) -> list[Control]:
        """The controls kept since the last call; never blocks."""
        controls = list(self._latest.values())
        self._latest.clear()
        return controls

    def close(self) -> None:
        """The avatar left: controls for it are dropped from now on (idempotent)."""
        self._owner.detach(self)


class OscAvatarControls(_ControlSocket):
    """One control port for the avatars of a process: `attach` gives each joining avatar its AvatarControls, `read`
    (once per pass of the frame loop) hands each control to the avatars it names."""

    def __init__(self, host: str, port: int) -> None:
        super().__init__(host, port)
        self._avatars: dict[str, AvatarControls] = {}
        self._every_style: frozenset[str] | None = None  # the styles of all avatars, found once per read

    def attach(self, name: str, styles: Iterable[str]) -> AvatarControls:
        """Start taking controls for avatar `name`, whose style controls may name `styles`."""
        self._avatars[name] = controls = AvatarControls(self, name, styles)
        return controls

    def detach(self, controls: AvatarControls) -> None:
        """Stop taking controls for the avatar of `controls` (what it holds is never polled again)."""
        if self._avatars.get(controls.name) is controls:
            del self._avatars[controls.name]

    def read(self) -> None:
        """Hand the controls of the datagrams waiting now (at most MAX_DATAGRAMS_PER_POLL) to their avatars; a
        datagram with any bad message is dropped whole. Of each control only the latest per target (an avatar, or
        every avatar) is handed on, in the order they came, so a flood costs a bounded amount of work. Never
        blocks."""
        latest: dict[tuple[str | None, type], Control] = {}
        self._every_style = None
        for messages, sender in self._datagrams():
            try:
                routed = [self._route(message) for message in messages]
            except ValueError as exc:
                self.reject(sender, exc)
                continue
            self.accepted += len(routed)
            for target, control in routed:
                _keep_latest(latest, (target, type(control)), control)
        for (target, _), control in latest.items():
            if target is not None:
                self._avatars[target].put(control)
                continue
            for avatar in self._avatars.values():
                if not isinstance(control, StyleControl) or control.name in avatar.styles:
                    avatar.put(control)

    def _route(self, message: OscMessage) -> tuple[str | None, Control]:
        """(the avatar's name, or None for every avatar; the control) of one message, or ValueError saying what is
        wrong with it. A plain style must be a style of some avatar (it reaches those that have it)."""
        if not message.address.startswith(AVATAR_PREFIX):
            if message.address == STYLE_ADDRESS and self._every_style is None:
                self._every_style = frozenset().union(*(avatar.styles for avatar in self._avatars.values()))
            return None, _control(message, self._every_style or frozenset())
        name, slash, leaf = message.address[len(AVATAR_PREFIX) :].partition("/")
        address = "/gesturecast/" + leaf
        if not slash or address not in _PLAIN:
            raise ValueError(f"unknown address {message.address[:64]!r}")
        avatar = self._avatars.get(name)
        if avatar is None:
            raise ValueError(f"no avatar named {name[:64]!r} is running")
        return name, _control(OscMessage(address, message.typetags, message.args), avatar.styles)


def _keep_latest(latest: dict[Any, Control], key: object, control: Control) -> None:
    """Keep `control` in `latest` under `key` as the newest (moved to the end, so the order is that of arrival)."""
    latest.pop(key, None)
    latest[key] = control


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
