"""Faults during a live stream: the microphone disappearing and coming back, receivers that are down,
a full disk or unwritable path while recording, and Ctrl-C / SIGTERM leaving a complete BVH."""

from __future__ import annotations

import logging
import os
import resource
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from gesturecast.model.features.audio_io import resample
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.stream.cli import main
from gesturecast.stream.live.engine import Engine
from gesturecast.stream.live.recorder import BvhRecorder
from gesturecast.stream.live.session import SessionOptions, build_engine, stream_info
from gesturecast.stream.live.sources import MicSource, WavSource
from gesturecast.stream.live.streaming_generator import StreamingGenerator
from gesturecast.stream.wire.frame import Frame
from helpers.data import write_real_speech
from helpers.fake_microphone import FakeDevice, speech_clip

FPS = 30


class FrameProbe:
    """A publisher that keeps each frame's index and checks it is finite; `on_frame` runs for each one."""

    def __init__(self, on_frame: Callable[[Frame], None] | None = None) -> None:
        self.indices: list[int] = []
        self.finite = True
        self.on_frame = on_frame

    def publish(self, frame: Frame) -> None:
        self.indices.append(frame.index)
        self.finite &= bool(np.isfinite(frame.world_positions).all() and np.isfinite(frame.local_rotations).all())
        if self.on_frame is not None:
            self.on_frame(frame)

    def close(self) -> None:
        pass


def _cli(*args: str, limit_bytes: int | None = None, **popen: object) -> subprocess.Popen:
    """Start the CLI in a real process, optionally with a file size limit (writes past it fail with EFBIG)."""

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # fail the write instead of killing the process
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return subprocess.Popen(
        [sys.executable, "-m", "gesturecast.stream.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=limit if limit_bytes else None,
        **popen,
    )


@pytest.fixture(scope="module")
def model(trained_run: Path) -> PretrainedModel:
    torch.set_num_threads(1)
    return PretrainedModel.load(trained_run / "model.pt")


@pytest.fixture(scope="module")
def speech_wav(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Ten seconds of real speech (2.5 s of silence, then the ARCTIC sentences with pauses)."""
    return write_real_speech(tmp_path_factory.mktemp("faults") / "ten.wav", 10.0, lead=2.5)


# ---------------------------------------------------------------- microphone


def test_microphone_disappearing_mid_stream_is_reported_retried_and_resumed(
    model: PretrainedModel, data_dir: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """Through the engine with the default status path (a logged warning, which the CLI prints on stderr)."""
    rate = 48000
    speech = resample(speech_clip(data_dir, 2.0), 16000, rate).astype(np.float32)
    device = FakeDevice(speech, rate, speed=2.0, fault_at=int(0.5 * rate), fault="inactive", outage=0.4)
    mic = MicSource(None, stream_factory=device.factory, samplerate=rate, retry_seconds=0.1, stall_seconds=0.2)
    probe = FrameProbe()
    engine = Engine(
        mic, StreamingGenerator(model, next(iter(model.styles))), stream_info(model, None), [probe], status=None
    )
    with caplog.at_level(logging.WARNING, logger="gesturecast.stream.live.sources"):
        summary = engine.run(duration=1.5)
    messages = [r.getMessage() for r in caplog.records if r.name == "gesturecast.stream.live.sources"]
    assert len(messages) == 2, messages
    assert "stopped" in messages[0] and "retrying every 0.1 s" in messages[0] and "is back after" in messages[1]
    assert device.opened == 2 and device.failed_opens >= 1 and mic.restarts == 1
    assert probe.indices == list(range(len(probe.indices))) and probe.finite
    assert summary.frames == len(probe.indices) >= 1.5 * FPS  # the stream went on past the outage at 0.5 s


# ---------------------------------------------------------------- receivers that are down


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_receivers_down_or_going_away_never_stop_the_stream(trained_run: Path, speech_wav: Path) -> None:
    """OSC to a receiver that comes and goes (down, then up at frame 60, down again at 150), VMC to one that
    is never there: every frame is still made and published, the refusals are counted."""
    osc_port, vmc_port = _free_udp_port(), _free_udp_port()
    receiver: list[socket.socket] = []
    received: list[bytes] = []

    def receiver_comes_and_goes(frame: Frame) -> None:
        if frame.index == 60:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind(("127.0.0.1", osc_port))
            sock.setblocking(False)
            receiver.append(sock)
        elif frame.index == 150:
            _drain(receiver[0], received)
            receiver.pop().close()

    engine, _ = build_engine(
        SessionOptions(
            model=str(trained_run / "model.pt"),
            wav=str(speech_wav),
            fast=True,
            osc=f"127.0.0.1:{osc_port}",
            vmc=f"127.0.0.1:{vmc_port}",
        )
    )
    osc, vmc = engine.publishers
    probe = FrameProbe(receiver_comes_and_goes)
    engine.publishers.append(probe)
    engine.status = None
    summary = engine.run()
    assert summary.frames == len(probe.indices) == pytest.approx(10 * FPS, abs=1)
    assert probe.indices == list(range(summary.frames)) and probe.finite
    assert osc.stats.frames == vmc.stats.frames == summary.frames
    assert vmc.stats.send_errors > 0 and vmc.stats.last_error == "ECONNREFUSED"
    assert osc.stats.send_errors > 0 and osc.stats.last_error == "ECONNREFUSED"
    frames_seen = {int.from_bytes(d[28:32], "big") for d in received if d.startswith(b"/gesturecast/frame\0")}
    assert frames_seen and min(frames_seen) >= 60 and max(frames_seen) < 150  # got it while it was up


def _free_tcp_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _drain(sock: socket.socket, into: list[bytes]) -> None:
    while True:
        try:
            into.append(sock.recv(65536))
        except BlockingIOError:
            return


# ---------------------------------------------------------------- full disk, unwritable path


def test_recorder_on_a_full_disk_reports_and_the_stream_continues(
    model: PretrainedModel, tmp_path: Path, speech_wav: Path
) -> None:
    """The recording's data file replaced by /dev/full: writes fail with ENOSPC as on a full disk."""
    if not Path("/dev/full").exists():
        pytest.skip(reason="/dev/full is Linux-only")
    recorder = BvhRecorder(tmp_path / "rec.bvh", model.skeleton, model.full_skeleton, model.fps)
    full = os.open("/dev/full", os.O_WRONLY)
    os.dup2(full, recorder._fd)  # the recording's file descriptor now fails every write with ENOSPC
    os.close(full)
    probe = FrameProbe()
    status = _Lines()
    engine = Engine(
        WavSource(speech_wav, realtime=False),
        StreamingGenerator(model, next(iter(model.styles))),
        stream_info(model, None),
        [probe],
        recorder=recorder,
        status=status,
    )
    summary = engine.run()
    assert summary.frames == len(probe.indices) == pytest.approx(10 * FPS, abs=1)
    reported = [line for line in status.text.splitlines() if "rec.bvh" in line]
    assert reported == [
        f"{tmp_path / 'rec.bvh'}: recording stopped after 0 frames: No space left on device; the live stream continues"
    ]
    assert any("No space left on device" in note for note in summary.notes) and summary.recording_incomplete
    assert list(tmp_path.iterdir()) == []  # nothing was captured: no partial BVH, no temporary file


class _Lines:
    """A stand-in status stream that is not a terminal."""

    def __init__(self) -> None:
        self.text = ""

    def write(self, text: str) -> None:
        self.text += text

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False


def test_recording_hits_the_file_size_limit_and_the_stream_goes_on(
    trained_run: Path, speech_wav: Path, tmp_path: Path
) -> None:
    """A real OS write failure (RLIMIT_FSIZE: EFBIG, as a full disk gives ENOSPC) in a real process."""
    out = tmp_path / "rec.bvh"
    process = _cli(
        "stream",
        "--model",
        str(trained_run / "model.pt"),
        "--wav",
        str(speech_wav),
        "--fast",
        "--record",
        str(out),
        limit_bytes=100_000,
    )
    stdout, stderr = process.communicate(timeout=300)
    assert process.returncode == 1, stderr  # the recording is incomplete
    assert "Traceback" not in stderr
    failure = [line for line in stderr.splitlines() if "rec.bvh" in line]
    assert len(failure) == 1 and "recording stopped after" in failure[0] and "File too large" in failure[0]
    assert "the live stream continues" in failure[0]
    assert "streamed 300 frames" in stdout or "streamed 301 frames" in stdout, stdout
    kept = read_bvh(out).num_frames  # the frames written before the limit are kept, as a valid BVH
    assert 0 < kept < 300 and f"the {kept} frames before it are saved in {out}" in stdout, stdout
    assert out.stat().st_size <= 100_000 and not list(tmp_path.glob(".rec.bvh.*"))


def test_generate_onto_a_full_disk_is_one_line_and_leaves_nothing(
    trained_run: Path, speech_wav: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out.bvh"
    process = _cli(
        "generate",
        "--model",
        str(trained_run / "model.pt"),
        "--wav",
        str(speech_wav),
        "--out",
        str(out),
        limit_bytes=100_000,
    )
    _, stderr = process.communicate(timeout=300)
    assert process.returncode == 2 and "Traceback" not in stderr
    assert len(stderr.strip().splitlines()) == 1 and "out.bvh: File too large" in stderr, stderr
    assert list(tmp_path.iterdir()) == []


def test_recording_into_an_unwritable_folder_is_refused_at_start(
    trained_run: Path, speech_wav: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = Path("/proc/self")  # exists, and nobody (not even root) can create files in it
    if not folder.is_dir():
        pytest.skip(reason="needs Linux /proc")
    argv = [
        "stream",
        "--model",
        str(trained_run / "model.pt"),
        "--wav",
        str(speech_wav),
        "--fast",
        "--record",
        str(folder / "rec.bvh"),
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "rec.bvh: cannot write: no permission" in err, err


# ---------------------------------------------------------------- signals


@pytest.mark.parametrize(
    "signals",
    [(signal.SIGINT,), (signal.SIGINT, signal.SIGINT), (signal.SIGTERM,)],
    ids=["sigint", "sigint-twice", "sigterm-with-publishers"],
)
def test_signals_leave_a_complete_recording(
    trained_run: Path, speech_wav: Path, tmp_path: Path, signals: tuple[int, ...]
) -> None:
    out = tmp_path / "rec.bvh"
    publishers = (
        [
            "--osc",
            f"127.0.0.1:{_free_udp_port()}",
            "--vmc",
            f"127.0.0.1:{_free_udp_port()}",
            "--ws",
            f"127.0.0.1:{_free_tcp_port()}",
        ]
        if signals == (signal.SIGTERM,)
        else []
    )
    process = _cli(
        "stream",
        "--model",
        str(trained_run / "model.pt"),
        "--wav",
        str(speech_wav),
        "--loop",
        "--record",
        str(out),
        *publishers,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list(tmp_path.glob(".rec.bvh.*.tmp")) and process.poll() is None:
        time.sleep(0.1)
    time.sleep(1.5)
    for signum in signals:
        process.send_signal(signum)
        time.sleep(0.05)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 0, stderr
    assert "Traceback" not in stderr
    motion = read_bvh(out)
    assert motion.num_frames >= FPS and f"recorded {motion.num_frames} frames" in stdout
    assert np.isfinite(motion.rotations).all()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.bvh", "rec.face.csv"]
