"""Live controls per avatar over one OSC port (`gesturecast stream --avatars FILE --control-osc PORT`): a real
`gesturecast stream` process of the shipped model replaying real speech in real time, controls sent by python-osc
over UDP and each avatar's raw OSC stream decoded with python-osc. /gesturecast/avatar/b/energy 0 stills b while a
moves, a plain /gesturecast/energy 0 stills both, a style for one avatar changes only its style label, unknown names
and malformed datagrams change nothing and the streams stay at 30 fps. In process: an avatar without a face ignores
face controls as a --no-face stream does; an avatar that left takes no controls and a re-joined one starts from its
file values; names that cannot stand in an OSC address are refused."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
from pythonosc.osc_packet import OscPacket

from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.stream.cli import main
from gesturecast.stream.live.avatars import AvatarRunner, parse_avatars
from gesturecast.stream.live.session import SessionOptions, build_engine
from gesturecast.stream.wire.control_osc import LOG_LINES
from gesturecast.stream.wire.osc_publisher import FRAME_ADDRESS, POSITIONS_ADDRESS
from helpers.data import ARCTIC
from helpers.osc import UdpCollector, free_udp_port
from helpers.osc import osc_message as message

CLI = [sys.executable, "-m", "gesturecast.stream.cli"]
#: One loop of the replayed speech (s): each measured window is one, so every window hears the same audio.
LOOP_S = sf.info(ARCTIC[0]).duration
#: How long after a control the measuring starts (s): the energy ramp (0.3 s) and the frames in flight.
SETTLE_S = 0.8
#: A still avatar moves less than this fraction of a speaking one.
STILL = 0.4


def _avatar(name: str, osc: int, extra: str = "") -> str:
    """One [[avatar]] replaying ARCTIC speech in a loop (root locked) to raw OSC port `osc`."""
    return (
        f'[[avatar]]\nname = "{name}"\nwav = "{ARCTIC[0]}"\nloop = true\nroot = "locked"\nosc = "127.0.0.1:{osc}"\n'
        + extra
    )


def send(port: int, datagrams: list[bytes]) -> None:
    """Send the datagrams to 127.0.0.1:`port` and give loopback a moment."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        for datagram in datagrams:
            udp.sendto(datagram, ("127.0.0.1", port))
    time.sleep(0.05)


def window(collector: UdpCollector, start: float, end: float) -> tuple[float, float, set[str]]:
    """(frames per second, mean distance the joints moved per frame in metres, style labels) of the frames
    whose /gesturecast/frame message arrived in [start, end)."""
    frames: dict[int, dict] = {}
    for arrival, datagram in list(collector.arrivals):
        for timed in OscPacket(datagram).messages:
            address, params = timed.message.address, timed.message.params
            if address == FRAME_ADDRESS:
                frames.setdefault(params[0], {"positions": {}}).update(arrival=arrival, style=params[4])
            elif address == POSITIONS_ADDRESS:
                chunk = np.array(params[3:], dtype=np.float64).reshape(-1, 3)
                frames.setdefault(params[0], {"positions": {}})["positions"][params[2]] = chunk
    inside = [
        frame for _, frame in sorted(frames.items()) if frame["positions"] and start <= frame.get("arrival", -1.0) < end
    ]
    positions = np.stack([np.concatenate([f["positions"][k] for k in sorted(f["positions"])]) for f in inside])
    motion = float(np.linalg.norm(np.diff(positions, axis=0), axis=-1).mean())
    return len(inside) / (end - start), motion, {frame["style"] for frame in inside}


def _wait_for_line(path: Path, start: str, process: subprocess.Popen, timeout: float = 120.0) -> str:
    """The first line of the file `path` (the process's stdout) that begins with `start`."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and process.poll() is None:
        for line in path.read_text().splitlines():
            if line.startswith(start):
                return line
        time.sleep(0.1)
    pytest.fail(f"no line {start!r} on stdout: {path.read_text()!r}")


def test_controls_reach_the_avatar_they_name_in_a_live_process(tmp_path: Path) -> None:
    styles = list(PretrainedModel.load("default").styles)
    if len(styles) < 2:
        pytest.skip(reason="the shipped model has a single style: no style to switch to")
    first, other = styles[0], styles[1]
    a, b = UdpCollector(), UdpCollector()
    path = tmp_path / "avatars.toml"
    path.write_text(_avatar("a", a.port) + _avatar("b", b.port))
    port = free_udp_port()
    out, err = tmp_path / "stdout.txt", tmp_path / "stderr.txt"
    with out.open("w") as stdout, err.open("w") as stderr:
        process = subprocess.Popen(
            [*CLI, "stream", "--avatars", str(path), "--control-osc", str(port), "--duration", "60"],
            stdout=stdout,
            stderr=stderr,
        )
    try:
        line = _wait_for_line(out, "controls  <- ", process)
        assert f"udp://127.0.0.1:{port}" in line, line
        time.sleep(1.0)
        junk = [
            message("/gesturecast/avatar/zed/energy", (0.0, "f")),
            message("/gesturecast/avatar/a/energy", (3.0, "f")),
            message("/gesturecast/avatar/b/volume", (0.0, "f")),
            message("/gesturecast/avatar//energy", (0.0, "f")),
            message("/gesturecast/avatar/b/style", ("/etc/passwd.bvh", "s")),
            message("/gesturecast/energy", ("none", "s")),
            b"\x00\x01 not osc",
            b"/gesturecast/energy\x00",
        ]
        send(port, junk + [message("/gesturecast/avatar/zed/energy", (0.0, "f"))] * 300)
        start = time.monotonic()
        time.sleep(LOOP_S)
        junk_a, junk_b = window(a, start, start + LOOP_S), window(b, start, start + LOOP_S)

        send(port, [message("/gesturecast/avatar/b/energy", (0.0, "f"))])
        start = time.monotonic() + SETTLE_S
        time.sleep(SETTLE_S + LOOP_S)
        one_a, one_b = window(a, start, start + LOOP_S), window(b, start, start + LOOP_S)

        send(port, [message("/gesturecast/energy", (0, "i")), message("/gesturecast/avatar/a/style", (other, "s"))])
        start = time.monotonic() + SETTLE_S
        time.sleep(SETTLE_S + LOOP_S)
        both_a, both_b = window(a, start, start + LOOP_S), window(b, start, start + LOOP_S)
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=60) == 0, err.read_text()
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        a.stop()
        b.stop()
    windows = {"junk": (junk_a, junk_b), "b energy 0": (one_a, one_b), "energy 0": (both_a, both_b)}
    for phase, pair in windows.items():
        for (fps, _, _), name in zip(pair, "ab"):
            assert 27.0 <= fps <= 33.0, (phase, name, fps)
    assert junk_a[2] == junk_b[2] == {first}, windows  # junk changed no style ...
    assert junk_b[1] > STILL * junk_a[1] and junk_a[1] > STILL * junk_b[1], windows  # ... and stilled no one
    # still: breathing alone moves the joints about a fifth as much as speaking (over one loop of the speech)
    assert one_b[1] < STILL * one_a[1] and one_b[1] < STILL * junk_b[1], windows  # b still, a moving
    assert one_a[2] == one_b[2] == {first}, windows
    assert both_a[1] < STILL * junk_a[1] and both_b[1] < STILL * junk_b[1], windows  # both still
    assert both_a[2] == {other} and both_b[2] == {first}, windows  # the style reached a alone
    logged = err.read_text()
    assert "Traceback" not in logged, logged
    assert logged.count("ignored OSC control datagram") == LOG_LINES, logged  # rate-limited
    assert "no avatar named 'zed' is running" in logged, logged


def test_an_avatar_without_a_face_ignores_face_controls_as_a_no_face_stream_does(tmp_path: Path) -> None:
    path, port = tmp_path / "avatars.toml", free_udp_port()
    path.write_text(_avatar("a", 9101) + _avatar("b", 9102, "face = false\n"))
    face_controls = [message("/gesturecast/mouth_gain", (1.5, "f")), message("/gesturecast/gaze", (0.5, "f"), (0, "i"))]
    runner = AvatarRunner(path, fast=True, status=None, control_osc=("127.0.0.1", port))
    try:
        send(port, face_controls)
        runner.controls.read()
        faced, faceless = runner.loop.engine("a"), runner.loop.engine("b")
        faced.apply_controls()
        faceless.apply_controls()
    finally:
        runner.close()
    assert faced.face.mouth_gain == 1.5 and faced.face.gaze == (0.5, 0.0) and faced.summary.controls_applied == 2
    alone, _ = build_engine(
        SessionOptions(wav=str(ARCTIC[0]), face=False, control_osc=str(port), static_dir=None), status=None
    )
    try:
        send(port, face_controls)
        alone.apply_controls()
    finally:
        alone.close()
    assert faceless.summary.controls_ignored == alone.summary.controls_ignored == 2
    assert faceless.summary.controls_applied == alone.summary.controls_applied == 0
    assert faceless.summary.notes == alone.summary.notes and "this stream sends no face" in alone.summary.notes[0]


def test_an_avatar_that_left_takes_no_controls_and_a_rejoined_one_starts_from_its_file(tmp_path: Path) -> None:
    path, port = tmp_path / "avatars.toml", free_udp_port()
    path.write_text(_avatar("a", 9101) + _avatar("b", 9102))
    runner = AvatarRunner(path, fast=True, status=None, control_osc=("127.0.0.1", port))
    try:
        send(port, [message("/gesturecast/avatar/a/energy", (0.25, "f"))])
        runner.controls.read()
        runner.loop.engine("a").apply_controls()
        assert runner.loop.engine("a").generator.energy == 0.25 and runner.loop.engine("b").generator.energy == 1.0
        send(port, [message("/gesturecast/avatar/a/energy", (0.5, "f"))])
        runner.controls.read()  # held for a's next audio block, which never comes: a restarts first
        path.write_text(_avatar("a", 9101, "energy = 0.75\n"))  # a edited (it restarts), b removed
        runner.reload_if_changed()
        assert runner.names == ("a",)
        again = runner.loop.engine("a")
        again.apply_controls()
        assert again.generator.energy == 0.75 and again.summary.controls_applied == 0
        rejected = runner.controls.rejected
        send(port, [message("/gesturecast/avatar/b/energy", (0.0, "f"))])
        runner.controls.read()
        assert runner.controls.rejected == rejected + 1
        send(port, [message("/gesturecast/avatar/a/energy", (1.5, "f"))])
        runner.controls.read()
        again.apply_controls()
        assert again.generator.energy == 1.5
    finally:
        runner.close()


def test_names_that_cannot_stand_in_an_osc_address_are_refused_with_a_control_port(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "avatars.toml"
    path.write_text(_avatar("news anchor", 9101))
    assert parse_avatars(path)[0].name == "news anchor"  # without a control port any name goes
    flags = ["--fast", "--duration", "0.5"]  # were the name taken, the run would end by itself
    assert main(["stream", "--avatars", str(path), *flags, "--control-osc", str(free_udp_port())]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and f"{path}:2: avatar 'news anchor': with --control-osc the name" in error, error
    path.write_text(_avatar("anchor", 9101))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        taken = busy.getsockname()[1]
        assert main(["stream", "--avatars", str(path), *flags, "--control-osc", str(taken)]) == 2
    error = capsys.readouterr().err
    assert f"--control-osc: cannot listen on udp://127.0.0.1:{taken}: the port is in use" in error, error
