"""The OSC control input on a real UDP socket, fed datagrams built by python-osc (an independent encoder): style,
energy, mouth gain and gaze reach the listener, the latest value of each wins, malformed or out-of-range datagrams are
dropped with a rate-limited log, a poll never blocks and reads a bounded number of datagrams; end to end, a real
stream applies what OSC sends."""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Iterator

import pytest
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder

from gesturecast.model.core.errors import GesturecastError
from gesturecast.stream.live.session import SessionOptions, build_engine
from gesturecast.stream.wire.control_osc import LOG_LINES, MAX_DATAGRAMS_PER_POLL, OscControlListener
from gesturecast.stream.wire.ws_protocol import EnergyControl, GazeControl, MouthGainControl, StyleControl
from helpers.data import ARCTIC
from helpers.osc import free_udp_port, send_datagrams
from helpers.osc import osc_message as message


@pytest.fixture
def listener() -> Iterator[OscControlListener]:
    with_styles = OscControlListener("127.0.0.1", 0, styles=("calm", "lively"))
    yield with_styles
    with_styles.close()


def collect(listener: OscControlListener, timeout: float = 2.0) -> list:
    """Poll until something came (or `timeout`)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        controls = listener.poll()
        if controls:
            return controls
        time.sleep(0.01)
    return []


def test_style_energy_and_mouth_gain_arrive(listener: OscControlListener, sender: socket.socket) -> None:
    bundle = OscBundleBuilder(IMMEDIATELY)
    gain = OscMessageBuilder("/gesturecast/mouth_gain")
    gain.add_arg(1.5, "f")
    bundle.add_content(gain.build())
    send_datagrams(
        sender,
        listener.port,
        [
            message("/gesturecast/style", ("lively", "s")),
            message("/gesturecast/energy", (0.25, "f")),
            bundle.build().dgram,
        ],
    )
    assert collect(listener) == [StyleControl("lively"), EnergyControl(0.25), MouthGainControl(1.5)]
    send_datagrams(sender, listener.port, [message("/gesturecast/energy", (1, "i"))])
    assert collect(listener) == [EnergyControl(1.0)]
    assert listener.accepted == 4 and listener.rejected == 0


def test_the_latest_value_of_each_control_wins(listener: OscControlListener, sender: socket.socket) -> None:
    values = [round(0.01 * k, 2) for k in range(40)]
    send_datagrams(sender, listener.port, [message("/gesturecast/energy", (v, "f")) for v in values])
    (control,) = collect(listener)
    assert isinstance(control, EnergyControl) and control.value == pytest.approx(values[-1])
    assert listener.poll() == []


def test_bad_datagrams_are_dropped_and_logged_a_few_times(
    listener: OscControlListener, sender: socket.socket, caplog: pytest.LogCaptureFixture
) -> None:
    bad = [
        b"not osc at all",
        b"/gesturecast/energy\x00",  # no padding
        message("/gesturecast/energy", ("high", "s")),
        message("/gesturecast/energy", (1.6, "f")),
        message("/gesturecast/energy", (float("nan"), "f")),
        message("/gesturecast/energy", (-0.5, "f")),
        message("/gesturecast/energy", (True, "T")),
        message("/gesturecast/mouth_gain", (2.5, "f")),
        message("/gesturecast/mouth_gain"),
        message("/gesturecast/style", ("/etc/passwd.bvh", "s")),
        message("/gesturecast/style", (3, "i")),
        message("/gesturecast/volume", (1.0, "f")),
        message("/gesturecast/gaze", (1.5, "f"), (0.0, "f")),
        message("/gesturecast/gaze", (0.0, "f"), (float("-inf"), "f")),
        message("/gesturecast/gaze", (0.5, "f")),
        message("/gesturecast/gaze", (0.5, "f"), ("up", "s")),
    ]
    with caplog.at_level(logging.WARNING, logger="gesturecast.stream.wire.control_osc"):
        send_datagrams(sender, listener.port, bad * 3)
        assert listener.poll() == []
        send_datagrams(sender, listener.port, [message("/gesturecast/mouth_gain", (0.5, "f"))])
        assert collect(listener) == [MouthGainControl(0.5)]
    assert listener.rejected == 3 * len(bad) and listener.accepted == 1
    warnings = [record.getMessage() for record in caplog.records]
    assert len(warnings) == LOG_LINES and all("ignored OSC control datagram" in text for text in warnings)
    assert any("must be a number in [0, 1.5]" in text for text in warnings)


def test_gaze_arrives_and_the_latest_wins(listener: OscControlListener, sender: socket.socket) -> None:
    send_datagrams(
        sender,
        listener.port,
        [message("/gesturecast/gaze", (0.25, "f"), (-1, "i")), message("/gesturecast/gaze", (-1.0, "f"), (1.0, "f"))],
    )
    assert collect(listener) == [GazeControl(-1.0, 1.0)]
    send_datagrams(sender, listener.port, [message("/gesturecast/gaze", (1, "i"), (-0.5, "f"))])
    assert collect(listener) == [GazeControl(1.0, -0.5)]
    assert listener.accepted == 3 and listener.rejected == 0


def test_a_poll_never_blocks_and_reads_a_bounded_number(listener: OscControlListener, sender: socket.socket) -> None:
    started = time.perf_counter()
    assert listener.poll() == []
    assert time.perf_counter() - started < 0.01
    flood = [message("/gesturecast/energy", (0.5, "f"))] * (3 * MAX_DATAGRAMS_PER_POLL)
    send_datagrams(sender, listener.port, flood)
    polls = 0
    while collect(listener, timeout=0.2):
        polls += 1
    assert polls >= 3 and listener.accepted <= len(flood)  # at most MAX_DATAGRAMS_PER_POLL a call


def test_a_busy_port_is_one_clear_error(listener: OscControlListener) -> None:
    with pytest.raises(GesturecastError, match=rf"--control-osc: cannot listen on udp://127.0.0.1:{listener.port}"):
        OscControlListener("127.0.0.1", listener.port, styles=())


def test_a_stream_applies_what_osc_sends(sender: socket.socket) -> None:
    port = free_udp_port()
    options = SessionOptions(wav=str(ARCTIC[0]), loop=True, control_osc=str(port), static_dir=None)
    engine, endpoints = build_engine(options, status=None)
    assert f"controls  <- udp://127.0.0.1:{port}" in "\n".join(endpoints.lines())
    other = list(engine.info.styles)[1]
    stop = threading.Event()
    runner = threading.Thread(target=engine.run, kwargs={"stop": stop}, daemon=True)
    runner.start()
    try:
        send_datagrams(
            sender,
            port,
            [
                message("/gesturecast/energy", (0.0, "f")),
                message("/gesturecast/mouth_gain", (1.75, "f")),
                message("/gesturecast/style", (other, "s")),
                message("/gesturecast/gaze", (0.5, "f"), (-0.25, "f")),
            ],
        )
        end = time.monotonic() + 10.0
        while time.monotonic() < end and not (engine.frame.style == other and engine.generator.energy == 0.0):
            time.sleep(0.05)
    finally:
        stop.set()
        runner.join(10)
    assert not runner.is_alive()
    assert engine.generator.energy == 0.0 and engine.face.mouth_gain == 1.75 and engine.frame.style == other
    assert engine.face.gaze == (0.5, -0.25)
    assert engine.summary.controls_applied == 4 and engine.summary.controls_ignored == 0
