"""One OSC control port for many avatars, on a real UDP socket fed datagrams built by python-osc:
/gesturecast/avatar/NAME/... reaches that avatar only, the plain addresses reach every avatar (a style, those that
have it), the latest value of each control wins per avatar, unknown avatars and bad messages are dropped with the
rate-limited log, an avatar that left takes nothing and a re-attached one starts empty, a read never blocks and reads
a bounded number of datagrams; the names that can stand in an OSC address are told apart."""

from __future__ import annotations

import logging
import socket
import time
from collections.abc import Iterator

import pytest
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder

from gesturecast.stream.wire.control_osc import (
    LOG_LINES,
    MAX_DATAGRAMS_PER_POLL,
    OscAvatarControls,
    is_address_part,
)
from gesturecast.stream.wire.ws_protocol import EnergyControl, GazeControl, MouthGainControl, StyleControl
from helpers.osc import osc_message as message
from helpers.osc import send_datagrams

STYLES = ("calm", "lively")


def bundle(*messages: tuple[str, tuple[object, str]]) -> bytes:
    """A python-osc bundle of one-argument messages (address, (value, type tag))."""
    builder = OscBundleBuilder(IMMEDIATELY)
    for address, (value, tag) in messages:
        element = OscMessageBuilder(address)
        element.add_arg(value, tag)
        builder.add_content(element.build())
    return builder.build().dgram


@pytest.fixture
def controls() -> Iterator[OscAvatarControls]:
    port = OscAvatarControls("127.0.0.1", 0)
    yield port
    port.close()


def send(udp: socket.socket, controls: OscAvatarControls, datagrams: list[bytes]) -> None:
    """Send the datagrams, give loopback a moment, and hand what came to the avatars."""
    send_datagrams(udp, controls.port, datagrams)
    controls.read()


def test_an_avatar_address_reaches_that_avatar_only(controls: OscAvatarControls, sender: socket.socket) -> None:
    a, b = controls.attach("a", STYLES), controls.attach("b", STYLES)
    send(
        sender,
        controls,
        [
            message("/gesturecast/avatar/b/energy", (0.0, "f")),
            message("/gesturecast/avatar/a/style", ("lively", "s")),
            message("/gesturecast/avatar/a/gaze", (0.5, "f"), (-1, "i")),
            bundle(("/gesturecast/avatar/b/mouth_gain", (1.5, "f")), ("/gesturecast/avatar/a/energy", (1, "i"))),
        ],
    )
    assert a.poll() == [StyleControl("lively"), GazeControl(0.5, -1.0), EnergyControl(1.0)]
    assert b.poll() == [EnergyControl(0.0), MouthGainControl(1.5)]
    assert a.poll() == [] and b.poll() == []
    assert controls.accepted == 5 and controls.rejected == 0


def test_plain_addresses_reach_every_avatar_and_the_latest_wins(
    controls: OscAvatarControls, sender: socket.socket
) -> None:
    a, b = controls.attach("a", STYLES), controls.attach("b", ("calm",))
    values = [k / 64 for k in range(40)]  # exact in float32
    send(
        sender,
        controls,
        [message("/gesturecast/energy", (0.0, "f")), message("/gesturecast/avatar/b/energy", (1.0, "f"))]
        + [message("/gesturecast/avatar/a/energy", (v, "f")) for v in values]
        + [message("/gesturecast/gaze", (0.25, "f"), (0.5, "f")), message("/gesturecast/style", ("lively", "s"))],
    )
    assert a.poll() == [EnergyControl(values[-1]), GazeControl(0.25, 0.5), StyleControl("lively")]
    assert b.poll() == [EnergyControl(1.0), GazeControl(0.25, 0.5)]  # b has no style "lively"
    send(
        sender,
        controls,
        [message("/gesturecast/avatar/a/energy", (0.5, "f")), message("/gesturecast/energy", (1, "i"))],
    )
    assert a.poll() == [EnergyControl(1.0)] and b.poll() == [EnergyControl(1.0)]


def test_unknown_avatars_and_bad_messages_are_dropped_and_logged_a_few_times(
    controls: OscAvatarControls, sender: socket.socket, caplog: pytest.LogCaptureFixture
) -> None:
    a = controls.attach("a", ("calm",))
    bad = [
        message("/gesturecast/avatar/zed/energy", (0.0, "f")),
        message("/gesturecast/avatar/A/energy", (0.0, "f")),
        message("/gesturecast/avatar//energy", (0.0, "f")),
        message("/gesturecast/avatar/a", (0.0, "f")),
        message("/gesturecast/avatar/a/volume", (1.0, "f")),
        message("/gesturecast/avatar/a/energy/x", (0.0, "f")),
        message("/gesturecast/avatar/a/energy", (2.0, "f")),
        message("/gesturecast/avatar/a/energy", ("high", "s")),
        message("/gesturecast/avatar/a/gaze", (0.5, "f")),
        message("/gesturecast/avatar/a/style", ("lively", "s")),
        message("/gesturecast/style", ("lively", "s")),
        message("/gesturecast/energy", (float("nan"), "f")),
        bundle(("/gesturecast/avatar/a/energy", (0.0, "f")), ("/gesturecast/avatar/zed/energy", (0.0, "f"))),
        b"not osc at all",
    ]
    with caplog.at_level(logging.WARNING, logger="gesturecast.stream.wire.control_osc"):
        send(sender, controls, bad * 3)
        assert a.poll() == []
        send(sender, controls, [message("/gesturecast/avatar/a/mouth_gain", (0.5, "f"))])
        assert a.poll() == [MouthGainControl(0.5)]
    assert controls.rejected == 3 * len(bad) and controls.accepted == 1
    warnings = [record.getMessage() for record in caplog.records]
    assert len(warnings) == LOG_LINES and all("ignored OSC control datagram" in text for text in warnings)
    assert "no avatar named 'zed' is running" in warnings[0] and "no avatar named 'A'" in warnings[1]


def test_an_avatar_that_left_takes_nothing_and_a_rejoined_one_starts_empty(
    controls: OscAvatarControls, sender: socket.socket
) -> None:
    first = controls.attach("a", STYLES)
    send(sender, controls, [message("/gesturecast/avatar/a/energy", (0.5, "f"))])
    first.close()
    send(
        sender,
        controls,
        [message("/gesturecast/avatar/a/energy", (0.25, "f")), message("/gesturecast/energy", (0, "i"))],
    )
    assert controls.rejected == 1 and first.poll() == [EnergyControl(0.5)]  # nothing came after it left
    again = controls.attach("a", STYLES)
    assert again.poll() == []
    first.close()  # closing the old one again leaves the new one attached
    send(sender, controls, [message("/gesturecast/avatar/a/energy", (1.0, "f"))])
    assert again.poll() == [EnergyControl(1.0)]


def test_a_read_never_blocks_and_reads_a_bounded_number(controls: OscAvatarControls, sender: socket.socket) -> None:
    a = controls.attach("a", STYLES)
    started = time.perf_counter()
    controls.read()
    assert time.perf_counter() - started < 0.01 and a.poll() == []
    flood = [message("/gesturecast/avatar/a/energy", (0.5, "f"))] * (3 * MAX_DATAGRAMS_PER_POLL)
    send(sender, controls, flood)
    assert controls.accepted == MAX_DATAGRAMS_PER_POLL and a.poll() == [EnergyControl(0.5)]
    controls.read()
    assert controls.accepted == 2 * MAX_DATAGRAMS_PER_POLL


@pytest.mark.parametrize("name", ["alice", "Bob-2", "a_1.x", "host:7", "~me!"])
def test_names_that_stand_in_an_osc_address(name: str) -> None:
    assert is_address_part(name)


@pytest.mark.parametrize("name", ["", "news anchor", "a/b", "a*", "who?", "x{y}", "[1]", "a,b", "#1", "é", "tab\t"])
def test_names_that_cannot_stand_in_an_osc_address(name: str) -> None:
    assert not is_address_part(name)
