"""Many avatars in one process: the batched generator equals separate generators (also across joins,
leaves and held rows), the avatars file and its one-line errors, file-watched join/leave, and the CLI
publishing two avatars to their own UDP ports."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.inference.backends import make_step_backend
from gesturecast.model.inference.numpy_step import NumpyStepModel
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.inference.torch_step import TorchStepBackend
from gesturecast.stream.cli import main
from gesturecast.stream.live.avatars import AvatarRunner, parse_avatars
from gesturecast.stream.live.batched import BatchedGenerator
from gesturecast.stream.live.engine import Engine, fill_many
from gesturecast.stream.live.session import pick_skeleton_map, stream_info
from gesturecast.stream.live.sources import NoAudio
from gesturecast.stream.live.streaming_generator import Pose, StreamingGenerator
from gesturecast.stream.wire.osc_codec import decode_packet, iter_messages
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
    return StreamingGenerator(
        model,
        styles[k % len(styles)],
        seed=10 + k,
        temperature=0.8,
        root_mode=ROOTS[k % 3],
        backend=make_step_backend(model, backend),
    )


def _alone(model: PretrainedModel, k: int, audio: np.ndarray, backend: str | None = None) -> list[Pose]:
    """Avatar k's poses from its own StreamingGenerator (on the given step backend, default numpy)."""
    generator = _lane(model, k, backend)
    return [
        pose for start in range(0, len(audio), CHUNKS[k]) for pose in generator.push(audio[start : start + CHUNKS[k]])
    ]


def _assert_same(got: list[Pose], want: list[Pose]) -> None:
    """Same frames, same poses (float32 tolerances: batched matmuls sum in another order)."""
    assert [p.index for p in got] == [p.index for p in want]
    for field in ("world_positions", "local_rotations", "root_position"):
        torch.testing.assert_close(
            np.stack([getattr(p, field) for p in got]).astype(np.float32),
            np.stack([getattr(p, field) for p in want]).astype(np.float32),
        )


def _feed(batch: BatchedGenerator, name: str, audio: np.ndarray, chunk: int, start: int) -> int:
    """Push one chunk of a clip into a stream; returns the next start."""
    batch.push(name, audio[start : start + chunk])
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
        chunks = {
            name: clips[k][starts[k] : starts[k] + CHUNKS[k]]
            for k, name in enumerate(names)
            if starts[k] < len(clips[k])
        }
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


def test_step_ready_gives_what_step_gives_frame_by_frame(model, clips):
    """`step_ready` (every frame the lanes have audio for, stepped one by one and decoded together) gives the Poses
    `step` gives one frame at a time, bit for bit, in order, and at most `most` frames a call."""
    batches = [BatchedGenerator(model, make_step_backend(model)) for _ in range(2)]
    for batch in batches:
        for k in range(2):
            batch.add(f"avatar{k}", _lane(model, k))
    by_step: list[dict[str, Pose]] = []
    by_block: list[dict[str, Pose]] = []
    block = 8533  # 16 frames of audio, a --fast replay's block
    for start in range(0, len(clips[0]), block):
        for batch in batches:
            batch.push_many({f"avatar{k}": clips[k][start : start + block] for k in range(2)})
        while batches[0].ready():
            by_step.append(batches[0].step())
        while batches[1].ready():
            frames = batches[1].step_ready(most=10)
            assert 0 < len(frames) <= 10
            by_block += frames
    assert len(by_step) == len(by_block) > 80
    for one, other in zip(by_step, by_block):
        assert one.keys() == other.keys()
        for name, pose in one.items():
            assert pose.index == other[name].index
            for field in ("features", "world_positions", "local_rotations", "root_rotation", "root_position"):
                np.testing.assert_array_equal(getattr(pose, field), getattr(other[name], field))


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
    alone = [
        Engine(NoAudio(), batch.generator(n), info, [], retargeter=pick_skeleton_map(model, None), status=None)
        for n in names
    ]
    for start in range(0, 20 * 533, 533):
        batch.push_many({name: clips[k % 3][start : start + 533] for k, name in enumerate(names)})
        while batch.ready():
            poses = batch.step()
            frames = fill_many(batched, [poses[n] for n in names])
            for engine, frame, name in zip(alone, frames, names):
                want = engine.fill(poses[name])
                assert frame.index == want.index and np.abs(frame.humanoid_rotations).sum() > 0
                for field in (
                    "humanoid_rotations",
                    "humanoid_positions",
                    "local_rotations",
                    "world_positions",
                    "root_position",
                ):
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
    path = _write(
        tmp_path / "avatars.toml",
        'model = "m.pt"\n'
        + AVATAR.format(name="a", wav="voice.wav", port=9)
        + '[[avatar]]\nname = "b"\nmic = true\ndevice = 3\nroot = "locked"\nmodel = "default"\n',
    )
    first, second = parse_avatars(path)
    assert first.wav == str(tmp_path / "voice.wav") and first.model == str(tmp_path / "m.pt") and first.loop
    assert second.mic and second.device == "3" and second.root == "locked" and second.model == "default"


BAD_FILES = [
    ("[[avatar]\nname = 1\n", "invalid TOML"),
    ('[[avatar]]\nname = "a"\nwav = "x.wav"\ncolour = "red"\n', "unknown key 'colour'"),
    ('speed = 2\n[[avatar]]\nname = "a"\nwav = "x.wav"\n', "unknown key 'speed'"),
    ('[[avatar]]\nname = "a"\nwav = "x.wav"\n[[avatar]]\nname = "a"\nwav = "y.wav"\n', "same name"),
    (
        '[[avatar]]\nname = "a"\nwav = "x.wav"\nosc = ":9001"\n[[avatar]]\nname = "b"\nwav = "y.wav"\n'
        'osc = "127.0.0.1:9001"\n',
        "same osc destination",
    ),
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
    path = _write(
        tmp_path / "avatars.toml", AVATAR.format(name="a", wav=data_dir / "speech" / "arctic_a0007.wav", port=9)
    )
    checkpoint = str(trained_run / "model.pt")
    for backend, kind in ((None, NumpyStepModel), ("torch", TorchStepBackend)):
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
    text = "".join(
        f'[[avatar]]\nname = "av{k}"\nwav = "{wav}"\nstyle = "{list(model.styles)[k % len(model.styles)]}"\n'
        f'seed = {k}\nosc = "127.0.0.1:{c.port}"\n'
        for k, (wav, c) in enumerate(zip(wavs, collectors))
    )
    path = _write(tmp_path / "avatars.toml", text)
    assert main(["stream", "--model", str(trained_run / "model.pt"), "--avatars", str(path), "--fast"]) == 0
    for wav, collector in zip(wavs, collectors):
        expected = len(StreamingGenerator(model, next(iter(model.styles))).push(load_audio(wav, 16000)))
        datagrams = collector.wait_for(10**6, timeout=1.0)
        frames = [m for d in datagrams for m in iter_messages(decode_packet(d)) if m.address == "/gesturecast/frame"]
        assert [int(m.args[0]) for m in frames] == list(range(expected))
