"""`gesturecast monitor` as a whole: its options and CLI errors, and the monitor against a live `gesturecast stream`
for raw OSC, VMC and WebSocket (the parts alone: test_monitor_assemblers, _stats and _plot)."""

from __future__ import annotations

import io
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.stream.tools.monitor import Monitor, MonitorOptions, UdpReceiver, plot_height, websocket_url
from gesturecast.stream.tools.monitor.plot import AXIS_COLORS, PLOT_WIDTH
from gesturecast.stream.wire.osc_publisher import frame_datagrams, skeleton_chunks, skeleton_datagrams
from helpers.osc import synthetic_frames, synthetic_info
from helpers.png import read_png

# ---------------------------------------------------------------- helpers


def assert_plot(path: Path, joints: int) -> None:
    """The PNG exists, decodes, has the size the layout gives for `joints` joints and draws all three curves."""
    image = read_png(path.read_bytes())
    assert image.shape == (plot_height(joints), PLOT_WIDTH, 3)
    for colour in AXIS_COLORS:
        assert (image == colour).all(axis=2).sum() > 200 * joints, colour


def free_port(kind: int) -> int:
    """A port nothing listens on now (for a subprocess that must be told its port)."""
    with socket.socket(socket.AF_INET, kind) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _run_monitor(monitor: Monitor, results: dict, key: str) -> threading.Thread:
    """Run `monitor` in a thread, storing (summary, printed text) under `key`."""

    def target() -> None:
        out = io.StringIO()
        results[key] = (monitor.run(out), out.getvalue())

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    return thread


# ---------------------------------------------------------------- options and the command line


def test_options_and_addresses_are_checked(tmp_path):
    with pytest.raises(InputFileError, match="nofolder"):
        Monitor(MonitorOptions("osc", "9000", plot=str(tmp_path / "nofolder" / "x.png")))
    with pytest.raises(InputFileError, match="PNG"):
        Monitor(MonitorOptions("osc", "9000", plot=str(tmp_path / "x.jpg")))
    with pytest.raises(GesturecastError, match="duration"):
        Monitor(MonitorOptions("vmc", "9000", duration=-1))
    with pytest.raises(GesturecastError, match="notaport"):
        Monitor(MonitorOptions("vmc", "localhost:notaport"))
    assert websocket_url("") == "ws://127.0.0.1:8765/?face=1" and websocket_url("9999") == "ws://127.0.0.1:9999/?face=1"
    assert websocket_url("ws://example.org:81/x") == "ws://example.org:81/x"
    with pytest.raises(GesturecastError, match="WebSocket URL"):
        websocket_url("http://example.org/")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        with pytest.raises(GesturecastError, match="cannot listen"):
            Monitor(MonitorOptions("osc", f"127.0.0.1:{busy.getsockname()[1]}"))


def test_cli_bad_input_is_one_line(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "gesturecast.stream.cli", "monitor", "--osc", "70000"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1 and "70000" in done.stderr


# ---------------------------------------------------------------- real sockets, synthetic frames


def test_udp_receiver_stamps_datagrams_in_order():
    receiver = UdpReceiver("127.0.0.1", 0)
    try:
        assert receiver.address == f"udp://127.0.0.1:{receiver.port}" and receiver.receive(timeout=0.0) == []
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
            for number in range(5):
                sender.sendto(b"datagram %d" % number, ("127.0.0.1", receiver.port))
        items, deadline = [], time.monotonic() + 10
        while len(items) < 5 and time.monotonic() < deadline:
            items += receiver.receive(timeout=0.2)
    finally:
        receiver.close()
    assert [payload for payload, _ in items] == [b"datagram %d" % number for number in range(5)]
    stamps = [stamp for _, stamp in items]
    assert stamps == sorted(stamps) and stamps[-1] <= time.monotonic()


def test_monitor_osc_over_udp_with_plot(tmp_path):
    """The whole monitor on a real socket: synthetic /gesturecast/... frames in, the summary and the plot out."""
    info = synthetic_info(joints=30, humanoid=24)
    port, plot = free_port(socket.SOCK_DGRAM), tmp_path / "osc.png"
    monitor = Monitor(
        MonitorOptions("osc", str(port), duration=60, idle=1.0, plot=str(plot), joints=("joint000", "Joint029", "Nope"))
    )
    results: dict = {}
    thread = _run_monitor(monitor, results, "osc")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        chunks = skeleton_chunks(info)
        for frame in synthetic_frames(info, 45):
            skeleton = skeleton_datagrams(info, chunks, frame.index, frame.time) if frame.index % 30 == 0 else []
            for datagram in skeleton + frame_datagrams(frame):
                sender.sendto(datagram, ("127.0.0.1", port))
            time.sleep(0.002)
    thread.join(timeout=30)
    summary, printed = results["osc"]
    assert summary.frames == 45 and (summary.first_index, summary.last_index) == (0, 44) and summary.joints == 30
    assert (summary.gaps, summary.incomplete, summary.undecodable, summary.foreign) == (0, 0, 0, 0)
    assert "Nope" in printed and "plot of Joint000, Joint029 (45 frames)" in summary.text()
    assert_plot(plot, 2)


# ---------------------------------------------------------------- against a live stream


@pytest.fixture(scope="module")
def live(data_dir, trained_run, tmp_path_factory):
    """One real-time `gesturecast stream` to all three transports, watched by an in-process OSC monitor, an
    in-process WebSocket monitor and a `gesturecast monitor --vmc` subprocess, each plotting."""
    out = tmp_path_factory.mktemp("monitor")
    osc_port, vmc_port = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM)
    ws_port = free_port(socket.SOCK_STREAM)
    results: dict = {}
    osc = Monitor(MonitorOptions("osc", f"127.0.0.1:{osc_port}", duration=120, idle=2.0, plot=str(out / "osc.png")))
    ws = Monitor(
        MonitorOptions(
            "ws",
            f"ws://127.0.0.1:{ws_port}/",
            duration=120,
            idle=2.0,
            plot=str(out / "ws.png"),
            joints=("Head", "RightHand"),
        )
    )
    threads = [_run_monitor(osc, results, "osc"), _run_monitor(ws, results, "ws")]
    vmc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gesturecast.stream.cli",
            "monitor",
            "--vmc",
            str(vmc_port),
            "--idle",
            "2",
            "--duration",
            "120",
            "--plot",
            str(out / "vmc.png"),
            "--joints",
            "Head,LeftHand,RightHand,LeftFoot",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert "VMC on udp://127.0.0.1" in vmc.stdout.readline()  # listening before the stream starts
    stream = subprocess.run(
        [
            sys.executable,
            "-m",
            "gesturecast.stream.cli",
            "stream",
            "--model",
            str(trained_run / "model.pt"),
            "--wav",
            str(data_dir / "speech/arctic_a0007.wav"),
            "--osc",
            f"127.0.0.1:{osc_port}",
            "--vmc",
            f"127.0.0.1:{vmc_port}",
            "--ws",
            f"127.0.0.1:{ws_port}",
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    if stream.returncode != 0:
        vmc.kill()  # it would wait out --duration for frames that never come; the assert below says why
    vmc_out, vmc_err = vmc.communicate(timeout=60)
    for thread in threads:
        thread.join(timeout=60)
    assert stream.returncode == 0, stream.stderr
    sent = int(re.search(r"streamed (\d+) frames", stream.stdout).group(1))
    return {"sent": sent, "out": out, "results": results, "vmc": (vmc.returncode, vmc_out, vmc_err)}


def test_monitor_osc_live(live):
    summary, printed = live["results"]["osc"]
    assert summary.frames == live["sent"] > 100 and (summary.first_index, summary.last_index) == (0, live["sent"] - 1)
    assert (summary.gaps, summary.incomplete, summary.undecodable, summary.foreign) == (0, 0, 0, 0)
    assert 0.8 < summary.speed < 1.2 and summary.stream_fps == pytest.approx(30.0, rel=1e-3)
    assert 0 <= summary.delay_p50 <= summary.delay_p99 < 500 and summary.largest <= 1400
    assert summary.datagrams_per_frame > 4 and summary.joints == len(summary.names) and "Head" in summary.names
    assert re.search(r"\d+\.\d fps  frame \d+  gaps 0", printed), printed
    assert_plot(live["out"] / "osc.png", 3)


def test_monitor_vmc_cli_live(live):
    code, out, err = live["vmc"]
    assert code == 0, err
    frames = int(re.search(r"frames (\d+) \(indices 0\.\.(\d+)\), incomplete 0", out).group(1))
    assert frames == live["sent"] and "gaps 0 (0 frames missing)" in out, out
    # two body bundles, two of the procedural finger bones, and the face's (Blend/Val, Blend/Apply, OK, T)
    assert re.search(r"datagrams 5\.00 per frame, \d+ B per frame, largest \d+ B \(0 over 1400 B\)", out), out
    assert "delay p50" in out and "plot of Head, LeftHand, RightHand, LeftFoot" in out
    assert_plot(live["out"] / "vmc.png", 4)


def test_monitor_websocket_live(live):
    summary, printed = live["results"]["ws"]
    # the monitor connects once the server is up, possibly a few frames late; the server coalesces frames only
    # when its thread is starved for a whole frame period, which a loaded machine may do once or twice
    assert summary.last_index == live["sent"] - 1 and summary.first_index <= 10 and summary.missing <= 2
    assert summary.frames >= live["sent"] - 12 and summary.undecodable == 0
    assert summary.style and summary.joints == len(summary.names) > 0 and summary.largest == summary.bytes_per_frame
    assert "the server closed the connection" in printed
    assert_plot(live["out"] / "ws.png", 2)


def test_monitor_osc_fast_replay(data_dir, trained_run, tmp_path):
    port = free_port(socket.SOCK_DGRAM)
    plot = tmp_path / "never.png"
    monitor = Monitor(MonitorOptions("osc", str(port), duration=120, idle=2.0, plot=str(plot), joints=("NoSuchJoint",)))
    results: dict = {}
    thread = _run_monitor(monitor, results, "osc")
    stream = subprocess.run(
        [
            sys.executable,
            "-m",
            "gesturecast.stream.cli",
            "stream",
            "--model",
            str(trained_run / "model.pt"),
            "--wav",
            str(data_dir / "speech/arctic_a0007.wav"),
            "--fast",
            "--osc",
            f"127.0.0.1:{port}",
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    thread.join(timeout=60)
    assert stream.returncode == 0, stream.stderr
    summary, _ = results["osc"]
    sent = int(re.search(r"streamed (\d+) frames", stream.stdout).group(1))
    assert summary.frames == sent and summary.gaps == 0 and summary.incomplete == 0
    assert summary.speed > 1.25 and "faster than the clock" in summary.text()
    assert "NoSuchJoint" in summary.plot_error and "Head" in summary.plot_error and not plot.exists()
