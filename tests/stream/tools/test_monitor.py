"""`gesturecast monitor`: frame assembly per transport, gap and delay statistics, the PNG writer, and the
monitor against a live `gesturecast stream` for raw OSC, VMC and WebSocket."""

from __future__ import annotations

import io
import re
import socket
import struct
import subprocess
import sys
import threading
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
from helpers.prerequisites import missing

from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.geometry.rotations import quat_from_axis_angle
from gesturecast.stream.tools.monitor import (
    FrameArrival,
    JointSelection,
    Monitor,
    MonitorOptions,
    MonitorStats,
    OscAssembler,
    VmcAssembler,
    fk_plan,
    plot_image,
    tags_match,
    vmc_world_positions,
    websocket_url,
)
from gesturecast.model.core.png import encode_png
from gesturecast.stream.wire.osc_publisher import frame_datagrams, skeleton_chunks, skeleton_datagrams
from gesturecast.stream.wire.vmc_publisher import VmcPublisher, pose_rows

from helpers.osc import synthetic_frames, synthetic_info

# ---------------------------------------------------------------- helpers


def read_png(data: bytes) -> np.ndarray:
    """Decode an 8-bit RGB, non-interlaced PNG whose rows all use filter 0 (what encode_png writes),
    checking the signature, every chunk's CRC and the IHDR fields; returns (H, W, 3) uint8."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    offset, chunks = 8, []
    while offset < len(data):
        (length,) = struct.unpack_from(">I", data, offset)
        kind, body = data[offset + 4 : offset + 8], data[offset + 8 : offset + 8 + length]
        (crc,) = struct.unpack_from(">I", data, offset + 8 + length)
        assert crc == zlib.crc32(kind + body) & 0xFFFFFFFF, kind
        chunks.append((kind, body))
        offset += 12 + length
    assert chunks[0][0] == b"IHDR" and chunks[-1] == (b"IEND", b"")
    width, height, depth, colour, compression, filtering, interlace = struct.unpack(">IIBBBBB", chunks[0][1])
    assert (depth, colour, compression, filtering, interlace) == (8, 2, 0, 0, 0)
    raw = zlib.decompress(b"".join(body for kind, body in chunks if kind == b"IDAT"))
    rows = np.frombuffer(raw, dtype=np.uint8).reshape(height, 1 + 3 * width)
    assert not rows[:, 0].any(), "filter type 0 on every row"
    return rows[:, 1:].reshape(height, width, 3)


def assert_plot(path: Path, joints: int) -> None:
    """The PNG exists, decodes, has the size the layout gives for `joints` joints and draws all three curves."""
    image = read_png(path.read_bytes())
    assert image.shape[1] == 960 and image.shape[0] == 28 + joints * (18 + 3 * 56) + 28
    for colour in ((200, 40, 40), (30, 140, 30), (40, 80, 210)):
        assert (image == colour).all(axis=2).sum() > 200 * joints, colour


def free_port(kind: int) -> int:
    """A port nothing listens on now (for a subprocess that must be told its port)."""
    with socket.socket(socket.AF_INET, kind) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def arrivals(frames: list[FrameArrival]) -> MonitorStats:
    stats = MonitorStats()
    for frame in frames:
        stats.add(frame)
    return stats


# ---------------------------------------------------------------- pure parts


def test_png_round_trip_and_plot_layout(tmp_path):
    rng = np.random.default_rng(0)
    pixels = rng.integers(0, 256, size=(7, 11, 3), dtype=np.uint8)
    np.testing.assert_array_equal(read_png(encode_png(pixels)), pixels)
    times = np.arange(90) / 30.0
    positions = np.stack([np.sin(times), np.cos(times) + 1.5, 0.01 * times], axis=-1)[:, None].repeat(2, axis=1)
    image = plot_image(times, positions, ["Head", "LeftHand"], "test plot")
    assert image.shape == (28 + 2 * (18 + 3 * 56) + 28, 960, 3)
    (tmp_path / "p.png").write_bytes(encode_png(image))
    assert_plot(tmp_path / "p.png", 2)
    with pytest.raises(ValueError):
        encode_png(pixels.astype(np.float32))


def test_tags_match():
    assert tags_match("ifi" + "ffff" * 3, "ifi", "ffff")
    assert not tags_match("ifi" + "fff", "ifi", "ffff")
    assert tags_match("ififs", "ififs", "") and not tags_match("ififsf", "ififs", "")
    assert tags_match("ifii" + "si" * 2, "ifii", "si") and not tags_match("ifiisis", "ifii", "si")


def _osc_datagrams(count: int, joints: int = 100):
    """Per frame, the datagrams OscPublisher sends for a 100-joint skeleton (frame 0: 2 skeleton chunks first),
    and the frame's world positions."""
    info = synthetic_info(joints=joints, humanoid=24)
    chunks = skeleton_chunks(info)
    for frame in synthetic_frames(info, count):
        skeleton = skeleton_datagrams(info, chunks, frame.index, frame.time) if frame.index == 0 else []
        yield [*skeleton, *frame_datagrams(frame)], frame.world_positions.copy()


def test_osc_frames_reassembled_incomplete_and_gaps_counted():
    selection = JointSelection(["joint005", "Joint099", "nope"])
    assembler = OscAssembler(selection)
    received, expected = [], {}
    for index, (datagrams, world) in enumerate(_osc_datagrams(12)):
        if index == 4:
            datagrams = datagrams[:-1]  # a lost position chunk: frame 4 cannot complete
        if index == 7:
            continue  # a lost frame: a gap
        expected[index] = world[[5, 99]]
        for datagram in datagrams:
            received += assembler.feed(datagram, time.monotonic())
    received += assembler.flush(time.monotonic())
    assert selection.names == ("Joint005", "Joint099") and selection.missing == ("nope",)
    assert "nope" in selection.note() and "Joint000" in selection.note()
    by_index = {frame.index: frame for frame in received}
    assert sorted(by_index) == [0, 1, 2, 3, 4, 5, 6, 8, 9, 10, 11]
    assert not by_index[4].complete and all(f.complete for i, f in by_index.items() if i != 4)
    assert by_index[0].datagrams == 2 + 2 + 2 + 2 and all(by_index[i].datagrams == 6 for i in (1, 2, 3, 5))
    assert max(frame.largest for frame in received) <= 1400
    for index, frame in by_index.items():
        if frame.complete:
            np.testing.assert_allclose(frame.sample, expected[index], atol=1e-6)  # float32 on the wire
    assert [frame.index for frame in received] == [0, 1, 2, 3, 5, 6, 4, 8, 9, 10, 11]  # 4 pushed out by 8
    summary = arrivals(received).summary("raw OSC", "test", 1.0)
    assert (summary.gaps, summary.missing, summary.late, summary.incomplete, summary.frames) == (1, 1, 0, 1, 11)
    assert assembler.undecodable == 0
    assert assembler.feed(b"not osc", 0.0) == [] and assembler.undecodable == 1


def test_vmc_forward_kinematics_on_a_known_pose():
    # right-handed: hips 1 m up, turned 90 degrees about +Z; the spine's 0.1 m rest offset then points to -X
    turn = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), np.pi / 2)
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    rows = np.concatenate([
        pose_rows(np.array([[0.0, 0.0, 0.5]]), identity[None]),  # root 0.5 m forward
        pose_rows(np.array([[0.0, 1.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.2, 0.0]]), np.stack([turn, identity, identity])),
    ]).astype(float)
    world = vmc_world_positions(rows[None], (-1, 0, 1))
    np.testing.assert_allclose(world[0], [[0.0, 1.0, 0.5], [-0.1, 1.0, 0.5], [-0.3, 1.0, 0.5]], atol=1e-6)
    order, parents = fk_plan({"Hips", "Spine", "Chest", "Neck", "Head", "LeftHand", "LeftShoulder",
                              "LeftUpperArm", "LeftLowerArm"}, ["Head", "LeftHand"])
    assert order == ("Hips", "Spine", "Chest", "Neck", "Head", "LeftShoulder", "LeftUpperArm", "LeftLowerArm",
                     "LeftHand")
    assert parents == (-1, 0, 1, 2, 3, 2, 5, 6, 7)  # Neck and LeftShoulder hang from Chest (no UpperChest)


def test_vmc_frames_end_at_time_and_a_lost_end_is_noticed():
    info = synthetic_info(joints=30, humanoid=24)
    publisher = VmcPublisher("127.0.0.1", free_port(socket.SOCK_DGRAM), info=info)
    selection = JointSelection(["Head", "leftupperarm"])
    assembler = VmcAssembler(selection, fps=30.0)
    frames = []
    try:
        for frame in synthetic_frames(info, 6):
            bundles = publisher.frame_bundles(frame)
            assert len(bundles) == 2
            if frame.index == 3:
                bundles = bundles[:1]  # its last bundle (with /VMC/Ext/T) is lost
            for bundle in bundles:
                frames += assembler.feed(bundle, time.monotonic())
    finally:
        publisher.close()
    assert [(f.index, f.complete) for f in frames] == [(0, True), (1, True), (2, True), (3, False), (4, True),
                                                       (5, True)]
    assert selection.names == ("Head", "LeftUpperArm") and len(assembler.names) == 24
    narrowed = JointSelection(["Head", "Joint003"])
    narrowed.resolve(["Hips", "Joint003", "Head"])
    narrowed.narrow({"Hips", "Head"})
    assert (narrowed.names, narrowed.indices, narrowed.missing) == (("Head",), (2,), ("Joint003",))
    samples = np.stack([f.sample for f in frames if f.sample is not None])
    assert assembler.plot_positions(samples).shape == (5, 2, 3)


def _timed(indices: list[int], late_ms: dict[int, float] | None = None) -> list[FrameArrival]:
    """Frames at 30 fps arriving with a 5 ms transit, plus `late_ms` extra for some indices."""
    late_ms = late_ms or {}
    return [FrameArrival(i, i / 30.0, 100.0 + i / 30.0 + 0.005 + late_ms.get(i, 0.0) / 1000, 2, 800, 500, 24)
            for i in indices]


def test_stats_gaps_late_restarts_and_delay():
    # frame 10 is 25 ms late, 20 is lost, 15 comes twice
    summary = arrivals(_timed([*range(0, 20), 15, *range(21, 40)], {10: 25.0})).summary("raw OSC", "test", 2.0)
    assert (summary.gaps, summary.missing, summary.late, summary.restarts) == (1, 1, 1, 0)
    assert summary.delay_p50 == pytest.approx(0.0, abs=1e-6) and summary.delay_max == pytest.approx(25.0, abs=1e-6)
    assert summary.jitter == pytest.approx(50.0 / 39, rel=1e-6)  # 25 ms up and down over 40 frames
    assert summary.stream_fps == pytest.approx(30.0) and summary.speed == pytest.approx(1.0, rel=1e-3)
    # 3..6 lost, then 5 arrives late: the gap splits in two; 3 and 4 then close one, 6 the other
    stats = arrivals(_timed([0, 1, 2, 7, 5]))
    assert (stats.gaps, stats.missing, stats.late) == (2, 3, 0)
    stats = arrivals(_timed([0, 1, 2, 7, 5, 3, 4, 6]))
    assert (stats.gaps, stats.missing, stats.late) == (0, 0, 0)
    stats = arrivals(_timed([*range(0, 500), 0, 1, 2]))
    assert (stats.restarts, stats.gaps, stats.late) == (1, 0, 0)
    line = MonitorStats().window_line(1.0, 1.0, "VMC")
    assert "no frames" in line
    fast = arrivals([FrameArrival(i, i / 30.0, 100.0 + i / 3000.0, 1, 10, 10, 1) for i in range(50)])
    assert "faster than the clock" in fast.summary("WebSocket", "test", 1.0).text()
    assert "faster than the clock" in fast.window_line(1.0, 1.0, "WebSocket")


def test_options_and_addresses_are_checked(tmp_path):
    with pytest.raises(InputFileError, match="nofolder"):
        Monitor(MonitorOptions("osc", "9000", plot=str(tmp_path / "nofolder" / "x.png")))
    with pytest.raises(InputFileError, match="PNG"):
        Monitor(MonitorOptions("osc", "9000", plot=str(tmp_path / "x.jpg")))
    with pytest.raises(GesturecastError, match="duration"):
        Monitor(MonitorOptions("vmc", "9000", duration=-1))
    with pytest.raises(GesturecastError, match="notaport"):
        Monitor(MonitorOptions("vmc", "localhost:notaport"))
    assert websocket_url("") == "ws://127.0.0.1:8765/" and websocket_url("9999") == "ws://127.0.0.1:9999/"
    assert websocket_url("ws://example.org:81/x") == "ws://example.org:81/x"
    with pytest.raises(GesturecastError, match="WebSocket URL"):
        websocket_url("http://example.org/")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        with pytest.raises(GesturecastError, match="cannot listen"):
            Monitor(MonitorOptions("osc", f"127.0.0.1:{busy.getsockname()[1]}"))


def test_cli_bad_input_is_one_line(tmp_path):
    done = subprocess.run([sys.executable, "-m", "gesturecast.stream.cli", "monitor", "--osc", "70000"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1 and "70000" in done.stderr


# ---------------------------------------------------------------- against a live stream


def _run_monitor(monitor: Monitor, results: dict, key: str) -> threading.Thread:
    """Run `monitor` in a thread, storing (summary, printed text) under `key`."""
    def target() -> None:
        out = io.StringIO()
        results[key] = (monitor.run(out), out.getvalue())

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    return thread


@pytest.fixture(scope="module")
def live(data_dir, trained_run, tmp_path_factory):
    """One real-time `gesturecast stream` to all three transports, watched by an in-process OSC monitor, an
    in-process WebSocket monitor and a `gesturecast monitor --vmc` subprocess, each plotting."""
    out = tmp_path_factory.mktemp("monitor")
    osc_port, vmc_port = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM)
    ws_port = free_port(socket.SOCK_STREAM)
    results: dict = {}
    osc = Monitor(MonitorOptions("osc", f"127.0.0.1:{osc_port}", duration=120, idle=2.0, plot=str(out / "osc.png")))
    ws = Monitor(MonitorOptions("ws", f"ws://127.0.0.1:{ws_port}/", duration=120, idle=2.0, plot=str(out / "ws.png"),
                                joints=("Head", "RightHand")))
    threads = [_run_monitor(osc, results, "osc"), _run_monitor(ws, results, "ws")]
    vmc = subprocess.Popen([sys.executable, "-m", "gesturecast.stream.cli", "monitor", "--vmc", str(vmc_port),
                            "--idle", "2", "--duration", "120", "--plot", str(out / "vmc.png"), "--joints",
                            "Head,LeftHand,RightHand,LeftFoot"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert "VMC on udp://127.0.0.1" in vmc.stdout.readline()  # listening before the stream starts
    stream = subprocess.run([sys.executable, "-m", "gesturecast.stream.cli", "stream", "--model",
                             str(trained_run / "model.pt"), "--wav", str(data_dir / "speech/arctic_a0007.wav"),
                             "--osc", f"127.0.0.1:{osc_port}", "--vmc", f"127.0.0.1:{vmc_port}",
                             "--ws", f"127.0.0.1:{ws_port}"], capture_output=True, text=True, timeout=180)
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
    assert summary.datagrams_per_frame > 4 and summary.joints == 24 and "Head" in summary.names
    assert re.search(r"\d+\.\d fps  frame \d+  gaps 0", printed), printed
    assert_plot(live["out"] / "osc.png", 3)


def test_monitor_vmc_cli_live(live):
    code, out, err = live["vmc"]
    assert code == 0, err
    frames = int(re.search(r"frames (\d+) \(indices 0\.\.(\d+)\), incomplete 0", out).group(1))
    assert frames == live["sent"] and "gaps 0 (0 frames missing)" in out, out
    assert re.search(r"datagrams 2\.00 per frame, \d+ B per frame, largest \d+ B \(0 over 1400 B\)", out), out
    assert "delay p50" in out and "plot of Head, LeftHand, RightHand, LeftFoot" in out
    assert_plot(live["out"] / "vmc.png", 4)


def test_monitor_websocket_live(live):
    summary, printed = live["results"]["ws"]
    # the monitor connects once the server is up, possibly a few frames late; the server coalesces frames only
    # when its thread is starved for a whole frame period, which a loaded machine may do once or twice
    assert summary.last_index == live["sent"] - 1 and summary.first_index <= 10 and summary.missing <= 2
    assert summary.frames >= live["sent"] - 12 and summary.undecodable == 0
    assert summary.style and summary.joints == 24 and summary.largest == summary.bytes_per_frame
    assert "the server closed the connection" in printed
    assert_plot(live["out"] / "ws.png", 2)


def test_monitor_osc_fast_replay(data_dir, trained_run, tmp_path):
    port = free_port(socket.SOCK_DGRAM)
    plot = tmp_path / "never.png"
    monitor = Monitor(MonitorOptions("osc", str(port), duration=120, idle=2.0, plot=str(plot), joints=("NoSuchJoint",)))
    results: dict = {}
    thread = _run_monitor(monitor, results, "osc")
    stream = subprocess.run([sys.executable, "-m", "gesturecast.stream.cli", "stream", "--model",
                             str(trained_run / "model.pt"), "--wav", str(data_dir / "speech/arctic_a0007.wav"),
                             "--fast", "--osc", f"127.0.0.1:{port}"], capture_output=True, text=True, timeout=180)
    thread.join(timeout=60)
    assert stream.returncode == 0, stream.stderr
    summary, _ = results["osc"]
    sent = int(re.search(r"streamed (\d+) frames", stream.stdout).group(1))
    assert summary.frames == sent and summary.gaps == 0 and summary.incomplete == 0
    assert summary.speed > 1.25 and "faster than the clock" in summary.text()
    assert "NoSuchJoint" in summary.plot_error and "Head" in summary.plot_error and not plot.exists()


# ---------------------------------------------------------------- the Unity receiver (C#, outside Unity)

UNITY_DIR = Path(__file__).resolve().parents[3] / "clients" / "unity"


def test_unity_receiver_compiles_and_behaves_against_stubs(tmp_path):
    """clients/unity/GesturecastOscReceiver.cs compiled by Mono's mcs against the documented stubs of the
    UnityEngine and OscJack types it uses, without warnings; then stubs/ReceiverCheck.cs runs its logic."""
    import shutil

    if shutil.which("mcs") is None or shutil.which("mono") is None:
        missing("Mono's C# compiler is not installed (Debian: apt-get install mono-mcs)")
    sources = [str(UNITY_DIR / "GesturecastOscReceiver.cs"), str(UNITY_DIR / "stubs/UnityEngineStubs.cs"),
               str(UNITY_DIR / "stubs/OscJackStubs.cs")]
    library = subprocess.run(["mcs", "-target:library", "-warn:4", f"-out:{tmp_path / 'receiver.dll'}", *sources],
                             capture_output=True, text=True, timeout=120)
    assert library.returncode == 0, library.stdout + library.stderr
    assert "GesturecastOscReceiver.cs" not in library.stdout + library.stderr, library.stdout  # no warnings
    check = subprocess.run(["mcs", "-warn:4", f"-out:{tmp_path / 'check.exe'}", *sources,
                            str(UNITY_DIR / "stubs/ReceiverCheck.cs")], capture_output=True, text=True, timeout=120)
    assert check.returncode == 0, check.stdout + check.stderr
    run = subprocess.run(["mono", str(tmp_path / "check.exe")], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "all checks passed" in run.stdout and "FAIL" not in run.stdout, run.stdout
