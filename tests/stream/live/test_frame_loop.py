"""The one frame loop: a single stream is a batch of one with the generator's exact poses; every avatar keeps
pacing, controls, root modes, latency and its recorder-failure report; failed joins leak nothing; build_engine
returns the addresses it bound."""

from __future__ import annotations

import io
import os
import resource
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.inference.backends import make_step_backend
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.stream.live.avatars import AvatarRunner, parse_avatars
from gesturecast.stream.live.engine import Engine
from gesturecast.stream.live.session import SessionOptions, SharedModel, build_engine, pick_skeleton_map, stream_info
from gesturecast.stream.live.sources import NoAudio, WavSource
from gesturecast.stream.live.streaming_generator import StreamingGenerator
from gesturecast.stream.wire.frame import Frame
from gesturecast.stream.wire.osc_codec import decode_packet, iter_messages
from gesturecast.stream.wire.ws_protocol import StyleControl
from helpers.osc import UdpCollector


class FrameProbe:
    """A publisher that keeps a copy of what every frame carried and when it left, with the engine's paced slot
    for it at that moment."""

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self.indices: list[int] = []
        self.styles: list[str] = []
        self.root_positions: list[np.ndarray] = []
        self.world_positions: list[np.ndarray] = []
        self.humanoid_rotations: list[np.ndarray] = []
        self.late_by: list[float] = []

    def publish(self, frame: Frame) -> None:
        self.late_by.append(time.monotonic() - self.engine.slot(frame.index))
        self.indices.append(frame.index)
        self.styles.append(frame.style)
        self.root_positions.append(frame.root_position.copy())
        self.world_positions.append(frame.world_positions.copy())
        self.humanoid_rotations.append(frame.humanoid_rotations.copy())

    def close(self) -> None:
        pass


@pytest.fixture(scope="module")
def shipped() -> PretrainedModel:
    """The shipped default model (its skeleton has a shipped map, so frames carry retargeted humanoid bones)."""
    return PretrainedModel.load("default")


def test_single_stream_is_a_batch_of_one_with_the_generators_exact_poses(shipped, data_dir):
    """`Engine.run` (what `gesturecast stream` runs) goes through the frame loop's BatchedGenerator and publishes
    exactly what a lone StreamingGenerator and Engine.fill make for the same audio blocks."""
    model, wav = shipped, data_dir / "speech" / "arctic_a0007.wav"
    retargeter = pick_skeleton_map(model, None)
    assert retargeter is not None
    info = stream_info(model, retargeter)
    style = list(model.styles)[-1]
    engine = Engine(
        WavSource(wav, realtime=False),
        StreamingGenerator(model, style, root_mode="free"),
        info,
        [],
        retargeter,
        status=None,
    )
    probe = FrameProbe(engine)
    engine.publishers.append(probe)
    summary = engine.run()
    generator = StreamingGenerator(model, style, root_mode="free")
    alone = Engine(NoAudio(), generator, info, [], retargeter, status=None)
    audio, block = load_audio(wav, 16000), WavSource(wav).block
    want = [pose for start in range(0, len(audio), block) for pose in generator.push(audio[start : start + block])]
    assert summary.frames == len(want) == len(probe.indices) > 100 and probe.indices == list(range(len(want)))
    for k, pose in enumerate(want):
        frame = alone.fill(pose)
        assert np.array_equal(probe.world_positions[k], frame.world_positions)
        assert np.array_equal(probe.humanoid_rotations[k], frame.humanoid_rotations)
    assert np.isfinite(summary.latency_p50_ms) and summary.wall_seconds > 0


def _avatar(name: str, wav: Path, **keys: object) -> str:
    """One [[avatar]] table."""
    return f'[[avatar]]\nname = "{name}"\nwav = "{wav}"\n' + "".join(f"{k} = {v}\n" for k, v in keys.items())


def test_every_avatar_has_pacing_controls_root_modes_and_latency(tmp_path, data_dir, shipped):
    """Two real-time avatars in one loop: each frame leaves at or after its paced slot; a style control reaches
    its avatar only; a locked root stays at the origin; each has its latency figures."""
    wav = data_dir / "speech" / "arctic_a0007.wav"
    path = _written(tmp_path / "avatars.toml", _avatar("a", wav) + _avatar("b", wav, root='"locked"'))
    runner = AvatarRunner(path, duration=1.0, status=None)
    probes = {name: FrameProbe(runner.loop.engine(name)) for name in runner.names}
    for name, probe in probes.items():
        runner.loop.engine(name).publishers.append(probe)
    first, other = list(shipped.styles)[0], list(shipped.styles)[-1]
    runner.loop.engine("a").inbox.submit(StyleControl(other))
    summaries = runner.run()
    assert set(summaries) == {"a", "b"}
    for name, probe in probes.items():
        assert probe.indices == list(range(len(probe.indices))) and len(probe.indices) >= 30
        assert np.isfinite(probe.late_by).all() and min(probe.late_by) >= 0.0, name  # paced: never before its slot
        assert np.isfinite(summaries[name].latency_p50_ms) and summaries[name].wall_seconds >= 1.0
    assert summaries["a"].controls_applied == 1 and probes["a"].styles[-1] == other
    assert summaries["b"].controls_applied == 0 and set(probes["b"].styles) == {first}
    assert np.abs(np.stack(probes["b"].root_positions)).max() == 0.0
    assert np.abs(np.stack(probes["a"].root_positions)).max() > 0.0


def test_an_avatars_failing_recording_is_reported_and_its_stream_goes_on(tmp_path, data_dir):
    """A real OS write failure (RLIMIT_FSIZE: EFBIG, as a full disk gives ENOSPC) in a real `stream --avatars`
    process: the avatar's recording failure is one line naming its file, and both avatars stream every frame."""
    wav = data_dir / "speech" / "arctic_a0007.wav"
    collectors = [UdpCollector(), UdpCollector()]
    path = _written(
        tmp_path / "avatars.toml",
        _avatar("a", wav, record=f'"{tmp_path / "a.bvh"}"', osc=f'"127.0.0.1:{collectors[0].port}"')
        + _avatar("b", wav, osc=f'"127.0.0.1:{collectors[1].port}"'),
    )

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # fail the write instead of killing the process
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))

    done = subprocess.run(
        [sys.executable, "-m", "gesturecast.stream.cli", "stream", "--avatars", str(path), "--fast"],
        capture_output=True,
        text=True,
        timeout=300,
        preexec_fn=limit,
    )
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr  # 1: a recording is incomplete
    failure = [line for line in done.stderr.splitlines() if "a.bvh" in line]
    assert len(failure) == 1 and "recording stopped after" in failure[0] and "File too large" in failure[0], failure
    assert failure[0].endswith("the live stream continues")
    expected = len(StreamingGenerator(PretrainedModel.load("default"), "neutral").push(load_audio(wav, 16000)))
    for collector in collectors:
        frames = [
            m
            for d in collector.wait_for(10**6, timeout=1.0)
            for m in iter_messages(decode_packet(d))
            if m.address == "/gesturecast/frame"
        ]
        assert [int(m.args[0]) for m in frames] == list(range(expected))


def _open_descriptors() -> int:
    return len(os.listdir("/proc/self/fd"))


def test_failed_joins_close_everything_they_opened(tmp_path, data_dir):
    """An avatar whose WebSocket port is taken cannot join; its OSC and VMC sockets, recording and source are
    closed again: 20 failed joins (and one through a file reload) leave no descriptor open."""
    if not Path("/proc/self/fd").is_dir():
        pytest.skip(reason="counting open descriptors needs /proc")
    wav = data_dir / "speech" / "arctic_a0007.wav"
    path = _written(tmp_path / "avatars.toml", _avatar("a", wav))
    status = io.StringIO()
    runner = AvatarRunner(path, fast=True, status=status)
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        keys = {
            "osc": '"127.0.0.1:9"',
            "vmc": '"127.0.0.1:10"',
            "ws": f'"127.0.0.1:{port}"',
            "record": f'"{tmp_path / "b.bvh"}"',
        }
        taken = parse_avatars(_written(tmp_path / "b.toml", _avatar("b", wav, **keys)))[0]
        try:
            with pytest.raises(GesturecastError, match="address in use"):
                runner.join(taken)  # the first one also imports the publishers' modules
            before = _open_descriptors()
            for _ in range(20):
                with pytest.raises(GesturecastError, match="address in use"):
                    runner.join(taken)
            assert _open_descriptors() == before
            _written(path, _avatar("a", wav) + _avatar("b", wav, **keys))
            runner.reload_if_changed()
            assert runner.names == ("a",) and "avatar 'b' could not join" in status.getvalue()
            assert _open_descriptors() == before
        finally:
            runner.close()
    assert not list(tmp_path.glob("*.bvh")) and not list(tmp_path.glob(".b.bvh.*"))


def test_build_engine_returns_the_addresses_it_bound(data_dir, shipped):
    """The OSC and VMC destinations, and the WebSocket and viewer URLs of the port the server listens on."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    options = SessionOptions(
        wav=str(data_dir / "speech" / "arctic_a0007.wav"),
        fast=True,
        osc="127.0.0.1:9",
        vmc="",
        ws=f"127.0.0.1:{port}",
        static_dir=data_dir,
    )
    engine, endpoints = build_engine(options, SharedModel(shipped, make_step_backend(shipped)))
    try:
        assert endpoints.osc == ("127.0.0.1", 9) and endpoints.vmc == ("127.0.0.1", 39539)
        assert endpoints.ws_url == f"ws://127.0.0.1:{port}/" and endpoints.viewer_url == f"http://127.0.0.1:{port}/"
        with socket.create_connection(("127.0.0.1", port), timeout=5):
            pass  # it listens there
        assert endpoints.lines() == [
            "raw OSC   -> udp://127.0.0.1:9",
            "VMC       -> udp://127.0.0.1:39539",
            f"WebSocket -> ws://127.0.0.1:{port}/  (viewer: http://127.0.0.1:{port}/)",
        ]
    finally:
        engine.close()


def _written(path: Path, text: str) -> Path:
    """`path` after writing `text` to it."""
    path.write_text(text, encoding="utf-8")
    return path
