"""Many avatars in one process: the batched generator equals separate generators (also across joins,
leaves and held rows), the avatars file and its one-line errors, file-watched join/leave, and the CLI
publishing two avatars to their own UDP ports."""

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
import torch

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.inference.backends import make_step_backend
from gesturecast.model.inference.numpy_step import NumpyStepModel
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.nets.networks import GestureModel
from gesturecast.stream.cli import main
from gesturecast.stream.live.avatars import AvatarRunner, parse_avatars
from gesturecast.stream.live.batched import BatchedGenerator
from gesturecast.stream.live.engine import Engine, fill_many
from gesturecast.stream.live.session import SessionOptions, SharedModel, build_engine, pick_skeleton_map, stream_info
from gesturecast.stream.live.sources import NoAudio, WavSource
from gesturecast.stream.live.streaming_generator import Pose, StreamingGenerator
from gesturecast.stream.wire.frame import Frame
from gesturecast.stream.wire.osc_codec import decode_packet, iter_messages
from gesturecast.stream.wire.ws_protocol import StyleControl
from helpers.osc import UdpCollector

SECONDS = 3.0
CHUNKS = (533, 160, 4096)
ROOTS = ("free", "anchored", "locked")


@pytest.fixture(scope="module")
def model(trained_run: Path) -> PretrainedModel:
    torch.set_num_threads(1)
    return PretrainedModel.load(str(trained_run / "model.pt"))


@pytest.fixture(scope="module")
def clips(data_dir: Path) -> list[np.ndarray]:
    """Three different real speech clips, SECONDS long at 16 kHz (the third: the first sentence from 0.5 s on)."""
    first, second = (load_audio(data_dir / "speech" / name, 16000) for name in ("arctic_a0007.wav", "arctic_a0009.wav"))
    return [clip[start : start + int(16000 * SECONDS)] for clip, start in ((first, 0), (second, 0), (first, 8000))]


def _lane(model: PretrainedModel, k: int, backend: str | None = None) -> StreamingGenerator:
    """Avatar k: its own style, seed (sampled style, temperature > 0) and root mode."""
    styles = list(model.styles)
    return StreamingGenerator(model, styles[k % len(styles)], seed=10 + k, temperature=0.8, root_mode=ROOTS[k % 3],
                              backend=make_step_backend(model, backend))


def _alone(model: PretrainedModel, k: int, audio: np.ndarray, backend: str | None = None) -> list[Pose]:
    """Avatar k's poses from its own StreamingGenerator (on the given step backend, default numpy)."""
    generator = _lane(model, k, backend)
    return [pose for start in range(0, len(audio), CHUNKS[k]) for pose in generator.push(audio[start:start + CHUNKS[k]])]


def _assert_same(got: list[Pose], want: list[Pose]) -> None:
    """Same frames, same poses (float32 tolerances: batched matmuls sum in another order)."""
    assert [p.index for p in got] == [p.index for p in want]
    for field in ("world_positions", "local_rotations", "root_position"):
        torch.testing.assert_close(np.stack([getattr(p, field) for p in got]).astype(np.float32),
                                   np.stack([getattr(p, field) for p in want]).astype(np.float32))


def _feed(batch: BatchedGenerator, name: str, audio: np.ndarray, chunk: int, start: int) -> int:
    """Push one chunk of a clip into a stream; returns the next start."""
    batch.push(name, audio[start:start + chunk])
    return start + chunk


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_batched_equals_individual(model, clips, backend):
    batch = BatchedGenerator(model, make_step_backend(model, backend))
    names = [f"avatar{k}" for k in range(3)]
    for k, name in enumerate(names):
        batch.add(name, _lane(model, k))
    got: dict[str, list[Pose]] = {name: [] for name in names}
    starts = [0, 0, 0]
    while any(start < len(clips[k]) for k, start in enumerate(starts)) or batch.ready():
        # the streams that have audio left are fed together (one feature extraction for all, as the runner does)
        chunks = {name: clips[k][starts[k]:starts[k] + CHUNKS[k]] for k, name in enumerate(names)
                  if starts[k] < len(clips[k])}
        before = {name: batch.pending(name) for name in chunks}
        queued = batch.push_many(chunks)
        for k, name in enumerate(names):
            if name in chunks:
                assert batch.pending(name) == before[name] + queued[name]
                starts[k] += CHUNKS[k]
        while batch.ready():
            for name, pose in batch.step().items():
                got[name].append(pose)
    for k, name in enumerate(names):
        want = _alone(model, k, clips[k], backend)
        assert len(got[name]) >= len(want) - 2 and len(got[name]) > 80
        _assert_same(got[name], want[: len(got[name])])
    assert len(batch.step_seconds) > 80


def test_fill_many_retargets_shared_maps_in_one_call_as_fill_does(model, clips):
    """Four avatars, three sharing one retargeter (batched) and one with its own: every frame equals Engine.fill."""
    shared = pick_skeleton_map(model, None)
    assert shared is not None, "the test model's skeleton should fit a shipped map"
    info = stream_info(model, shared)
    maps = [shared, shared, pick_skeleton_map(model, None), shared]
    batch = BatchedGenerator(model)
    names = [f"avatar{k}" for k in range(4)]
    for k, name in enumerate(names):
        batch.add(name, _lane(model, k))
    batched = [Engine(NoAudio(), batch.generator(n), info, [], retargeter=r, status=None) for n, r in zip(names, maps)]
    alone = [Engine(NoAudio(), batch.generator(n), info, [], retargeter=pick_skeleton_map(model, None), status=None)
             for n in names]
    for start in range(0, 20 * 533, 533):
        batch.push_many({name: clips[k % 3][start:start + 533] for k, name in enumerate(names)})
        while batch.ready():
            poses = batch.step()
            frames = fill_many(batched, [poses[n] for n in names])
            for engine, frame, name in zip(alone, frames, names):
                want = engine.fill(poses[name])
                assert frame.index == want.index and np.abs(frame.humanoid_rotations).sum() > 0
                for field in ("humanoid_rotations", "humanoid_positions", "local_rotations", "world_positions",
                              "root_position"):
                    np.testing.assert_allclose(getattr(frame, field), getattr(want, field), atol=1e-12)
    assert batched[0].frame.humanoid_rotations is not batched[1].frame.humanoid_rotations
    assert not np.allclose(batched[0].frame.humanoid_rotations, batched[1].frame.humanoid_rotations)


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_join_leave_and_held_rows_leave_others_unchanged(model, clips, backend):
    """A and B start; C joins after 30 frames (the ring position is then mid-cycle); B leaves after 60;
    from frame 70 on A is fed late every third frame, so it is held while C steps alone."""
    batch = BatchedGenerator(model, make_step_backend(model, backend))
    batch.add("A", _lane(model, 0))
    batch.add("B", _lane(model, 1))
    got: dict[str, list[Pose]] = {"A": [], "B": [], "C": []}
    frame_samples = 16000 // int(model.fps)
    starts = {"A": 0, "B": 0, "C": 0}
    held = 0
    for tick in range(85):
        if tick == 30:
            batch.add("C", _lane(model, 2))
        if tick == 60:
            batch.remove("B")
        for name, k in (("A", 0), ("B", 1), ("C", 2)):
            late = name == "A" and tick >= 70 and tick % 3 == 0
            if name in batch.names and not late:
                starts[name] = _feed(batch, name, clips[k], frame_samples if tick else 2 * frame_samples, starts[name])
        poses = batch.step(hold_missing=True)
        held += "A" not in poses and "C" in poses
        for name, pose in poses.items():
            got[name].append(pose)
    while any(batch.pending(name) for name in batch.names):
        for name, pose in batch.step(hold_missing=True).items():
            got[name].append(pose)
    assert batch.names == ("A", "C") and held >= 3
    for name, k in (("A", 0), ("B", 1), ("C", 2)):
        want = _alone(model, k, clips[k], backend)
        assert len(got[name]) > 20
        _assert_same(got[name], want[: len(got[name])])


def test_remove_last_then_join_starts_fresh(model, clips):
    batch = BatchedGenerator(model)
    batch.add("A", _lane(model, 0))
    batch.push("A", clips[0][:8000])
    while batch.ready():
        batch.step()
    batch.remove("A")
    assert batch.names == () and batch.step() == {}
    batch.add("A", _lane(model, 0))
    batch.push("A", clips[0][:8000])
    poses = []
    while batch.ready():
        poses.extend(batch.step().values())
    _assert_same(poses, _alone(model, 0, clips[0][:8000]))


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


AVATAR = '[[avatar]]\nname = "{name}"\nwav = "{wav}"\nloop = true\nosc = "127.0.0.1:{port}"\n'


def test_avatars_file_resolves_paths_and_defaults(tmp_path, data_dir):
    (tmp_path / "voice.wav").symlink_to(data_dir / "speech" / "arctic_a0007.wav")
    path = _write(tmp_path / "avatars.toml", 'model = "m.pt"\n' + AVATAR.format(name="a", wav="voice.wav", port=9)
                  + '[[avatar]]\nname = "b"\nmic = true\ndevice = 3\nroot = "locked"\nmodel = "default"\n')
    first, second = parse_avatars(path)
    assert first.wav == str(tmp_path / "voice.wav") and first.model == str(tmp_path / "m.pt") and first.loop
    assert second.mic and second.device == "3" and second.root == "locked" and second.model == "default"


BAD_FILES = [
    ("[[avatar]\nname = 1\n", "invalid TOML"),
    ('[[avatar]]\nname = "a"\nwav = "x.wav"\ncolour = "red"\n', "unknown key 'colour'"),
    ('speed = 2\n[[avatar]]\nname = "a"\nwav = "x.wav"\n', "unknown key 'speed'"),
    ('[[avatar]]\nname = "a"\nwav = "x.wav"\n[[avatar]]\nname = "a"\nwav = "y.wav"\n', "same name"),
    ('[[avatar]]\nname = "a"\nwav = "x.wav"\nosc = ":9001"\n[[avatar]]\nname = "b"\nwav = "y.wav"\n'
     'osc = "127.0.0.1:9001"\n', "same osc destination"),
    ('[[avatar]]\nname = "a"\nwav = "x.wav"\nmic = true\n', "exactly one source"),
    ('[[avatar]]\nname = "a"\n', "exactly one source"),
    ('[[avatar]]\nname = "a"\nwav = "x.wav"\nseed = "one"\n', "seed must be int"),
    ('[[avatar]]\nname = "a"\nwav = "x.wav"\nloop = 1\n', "loop must be bool"),
    ('[[avatar]]\nname = "a"\nwav = "x.wav"\nroot = "floating"\n', "root must be one of"),
    ('[[avatar]]\nname = "a"\nwav = "x.wav"\nvmc = "host:port"\n', "vmc:"),
    ('[[avatar]]\nwav = "x.wav"\n', "needs a non-empty name"),
    ("", "no [[avatar]]"),
]


@pytest.mark.parametrize("text, needle", BAD_FILES, ids=[needle for _, needle in BAD_FILES])
def test_bad_avatars_file_is_one_line_naming_it(tmp_path, trained_run, capsys, text, needle):
    path = _write(tmp_path / "avatars.toml", text)
    assert main(["stream", "--model", str(trained_run / "model.pt"), "--avatars", str(path), "--fast"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(path) in err and needle in err, err


def test_missing_wav_and_single_avatar_flags_are_one_line(tmp_path, trained_run, capsys):
    path = _write(tmp_path / "avatars.toml", AVATAR.format(name="a", wav="missing.wav", port=9))
    model = str(trained_run / "model.pt")
    assert main(["stream", "--model", model, "--avatars", str(path), "--fast"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing.wav" in err, err
    assert main(["stream", "--model", model, "--avatars", str(path), "--osc", "127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--osc is per avatar" in err, err


def test_avatars_step_numpy_by_default_torch_on_request_and_refuse_onnx(tmp_path, trained_run, data_dir):
    path = _write(tmp_path / "avatars.toml", AVATAR.format(name="a", wav=data_dir / "speech" / "arctic_a0007.wav", port=9))
    checkpoint = str(trained_run / "model.pt")
    for backend, kind in ((None, NumpyStepModel), ("torch", GestureModel)):
        runner = AvatarRunner(path, model=checkpoint, fast=True, backend=backend, status=None)
        try:
            assert type(runner.batch_of("a").backend) is kind
        finally:
            runner.close()
    with pytest.raises(GesturecastError, match="--backend onnx is for one avatar"):
        AvatarRunner(path, model=checkpoint, backend="onnx", status=None)


def test_file_watch_joins_and_leaves(tmp_path, trained_run, data_dir):
    wav = data_dir / "speech" / "arctic_a0007.wav"
    path = _write(tmp_path / "avatars.toml", AVATAR.format(name="a", wav=wav, port=9))
    runner = AvatarRunner(path, model=str(trained_run / "model.pt"), fast=True, status=None)
    try:
        runner.reload_if_changed()
        assert runner.names == ("a",)
        _write(path, AVATAR.format(name="a", wav=wav, port=9) + AVATAR.format(name="b", wav=wav, port=10))
        runner.reload_if_changed()
        assert runner.names == ("a", "b") and runner.batch_of("a") is runner.batch_of("b")
        assert runner.batch_of("b").names == ("a", "b")
        _write(path, AVATAR.format(name="b", wav=wav, port=10) + "oops = [\n")
        runner.reload_if_changed()
        assert runner.names == ("a", "b")
        _write(path, AVATAR.format(name="b", wav=wav, port=11))
        runner.reload_if_changed()
        assert runner.names == ("b",) and set(runner.summaries) == {"a", "b"}  # b restarted: its port changed
        assert runner.batch_of("b").names == ("b",)
    finally:
        runner.close()


def test_cli_two_avatars_publish_all_frames_to_their_own_ports(tmp_path, trained_run, data_dir, model):
    wavs = [data_dir / "speech" / "arctic_a0007.wav", data_dir / "speech" / "arctic_a0009.wav"]
    collectors = [UdpCollector(), UdpCollector()]
    text = "".join(f'[[avatar]]\nname = "av{k}"\nwav = "{wav}"\nstyle = "{list(model.styles)[k % len(model.styles)]}"\n'
                   f'seed = {k}\nosc = "127.0.0.1:{c.port}"\n' for k, (wav, c) in enumerate(zip(wavs, collectors)))
    path = _write(tmp_path / "avatars.toml", text)
    assert main(["stream", "--model", str(trained_run / "model.pt"), "--avatars", str(path), "--fast"]) == 0
    for wav, collector in zip(wavs, collectors):
        expected = len(StreamingGenerator(model, next(iter(model.styles))).push(load_audio(wav, 16000)))
        datagrams = collector.wait_for(10 ** 6, timeout=1.0)
        frames = [m for d in datagrams for m in iter_messages(decode_packet(d)) if m.address == "/gesturecast/frame"]
        assert [int(m.args[0]) for m in frames] == list(range(expected))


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
    engine = Engine(WavSource(wav, realtime=False), StreamingGenerator(model, style, root_mode="free"), info, [],
                    retargeter, status=None)
    probe = FrameProbe(engine)
    engine.publishers.append(probe)
    summary = engine.run()
    generator = StreamingGenerator(model, style, root_mode="free")
    alone = Engine(NoAudio(), generator, info, [], retargeter, status=None)
    audio, block = load_audio(wav, 16000), WavSource(wav).block
    want = [pose for start in range(0, len(audio), block) for pose in generator.push(audio[start:start + block])]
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
    path = _write(tmp_path / "avatars.toml", _avatar("a", wav) + _avatar("b", wav, root='"locked"'))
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
    path = _write(tmp_path / "avatars.toml", _avatar("a", wav, record=f'"{tmp_path / "a.bvh"}"',
                                                     osc=f'"127.0.0.1:{collectors[0].port}"')
                  + _avatar("b", wav, osc=f'"127.0.0.1:{collectors[1].port}"'))

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # fail the write instead of killing the process
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))

    done = subprocess.run([sys.executable, "-m", "gesturecast.stream.cli", "stream", "--avatars", str(path), "--fast"],
                          capture_output=True, text=True, timeout=300, preexec_fn=limit)
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr  # 1: a recording is incomplete
    failure = [line for line in done.stderr.splitlines() if "a.bvh" in line]
    assert len(failure) == 1 and "recording stopped after" in failure[0] and "File too large" in failure[0], failure
    assert failure[0].endswith("the live stream continues")
    expected = len(StreamingGenerator(PretrainedModel.load("default"), "neutral").push(load_audio(wav, 16000)))
    for collector in collectors:
        frames = [m for d in collector.wait_for(10 ** 6, timeout=1.0) for m in iter_messages(decode_packet(d))
                  if m.address == "/gesturecast/frame"]
        assert [int(m.args[0]) for m in frames] == list(range(expected))


def _open_descriptors() -> int:
    return len(os.listdir("/proc/self/fd"))


def test_failed_joins_close_everything_they_opened(tmp_path, data_dir):
    """An avatar whose WebSocket port is taken cannot join; its OSC and VMC sockets, recording and source are
    closed again: 20 failed joins (and one through a file reload) leave no descriptor open."""
    if not Path("/proc/self/fd").is_dir():
        pytest.skip(reason="counting open descriptors needs /proc")
    wav = data_dir / "speech" / "arctic_a0007.wav"
    path = _write(tmp_path / "avatars.toml", _avatar("a", wav))
    status = io.StringIO()
    runner = AvatarRunner(path, fast=True, status=status)
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        keys = {"osc": '"127.0.0.1:9"', "vmc": '"127.0.0.1:10"', "ws": f'"127.0.0.1:{port}"',
                "record": f'"{tmp_path / "b.bvh"}"'}
        taken = parse_avatars(_write(tmp_path / "b.toml", _avatar("b", wav, **keys)))[0]
        try:
            with pytest.raises(GesturecastError, match="address in use"):
                runner.join(taken)  # the first one also imports the publishers' modules
            before = _open_descriptors()
            for _ in range(20):
                with pytest.raises(GesturecastError, match="address in use"):
                    runner.join(taken)
            assert _open_descriptors() == before
            _write(path, _avatar("a", wav) + _avatar("b", wav, **keys))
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
    options = SessionOptions(wav=str(data_dir / "speech" / "arctic_a0007.wav"), fast=True, osc="127.0.0.1:9", vmc="",
                             ws=f"127.0.0.1:{port}", static_dir=data_dir)
    engine, endpoints = build_engine(options, SharedModel(shipped, make_step_backend(shipped)))
    try:
        assert endpoints.osc == ("127.0.0.1", 9) and endpoints.vmc == ("127.0.0.1", 39539)
        assert endpoints.ws_url == f"ws://127.0.0.1:{port}/" and endpoints.viewer_url == f"http://127.0.0.1:{port}/"
        with socket.create_connection(("127.0.0.1", port), timeout=5):
            pass  # it listens there
        assert endpoints.lines() == ["raw OSC   -> udp://127.0.0.1:9", "VMC       -> udp://127.0.0.1:39539",
                                     f"WebSocket -> ws://127.0.0.1:{port}/  (viewer: http://127.0.0.1:{port}/)"]
    finally:
        engine.close()
