"""A non-finite pose is never published: the engine holds the last good pose, reports it once, counts it, and the
lane's network state starts afresh (only that avatar's row of a batch). Also: inputs that made every pose NaN
(huge style vectors in a checkpoint, a temperature of inf) are refused at load with one line."""

from __future__ import annotations

import dataclasses
import io
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.inference.backends import make_step_backend
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.nets.checkpoint import load_checkpoint, save_checkpoint
from gesturecast.model.nets.streaming import StreamState
from gesturecast.stream.cli import main
from gesturecast.stream.live.batched import batch_dims
from gesturecast.stream.live.engine import Engine
from gesturecast.stream.live.loop import FrameLoop
from gesturecast.stream.live.session import stream_info
from gesturecast.stream.live.sources import WavSource
from gesturecast.stream.live.streaming_generator import StreamingGenerator
from gesturecast.stream.wire.frame import Frame

BAD_STEP = 20


@pytest.fixture(scope="module")
def model() -> PretrainedModel:
    torch.set_num_threads(1)
    return PretrainedModel.load("default")


@pytest.fixture(scope="module")
def wav(data_dir: Path) -> Path:
    return data_dir / "speech" / "arctic_a0009.wav"


def _poison(state: Any, dims: Any, row: int) -> None:
    """Fill batch row `row` of every floating-point tensor of a state with NaN (dims: batch_dims of the state)."""
    for field in dataclasses.fields(state):
        value, dim = getattr(state, field.name), getattr(dims, field.name, None)
        if isinstance(value, np.ndarray) and value.dtype.kind == "f":
            np.moveaxis(value, dim, 0)[row] = math.nan
        elif isinstance(value, StreamState):
            _poison(value, dim, row)


class NanOnce:
    """A step backend that, at step BAD_STEP, returns NaN for batch row `row` and poisons that row's state (so the
    stream stays NaN unless its state is restarted)."""

    def __init__(self, model: PretrainedModel, row: int = 0) -> None:
        self.inner, self.row, self.steps = make_step_backend(model), row, 0
        probe, y0 = np.zeros(model.styles["calm"][0].shape, np.float32), model.initial_pose()
        self.dims = batch_dims(self.inner.init_state(1, probe, y0), self.inner.init_state(2, probe, y0))

    def init_state(self, batch: int, style_embedding: np.ndarray, y0: np.ndarray) -> Any:
        return self.inner.init_state(batch, style_embedding, y0)

    def restyle(self, state: Any, style_embedding: np.ndarray) -> Any:
        return self.inner.restyle(state, style_embedding)

    def step(self, audio_frame: np.ndarray, state: Any) -> tuple[np.ndarray, Any]:
        y, state = self.inner.step(audio_frame, state)
        self.steps += 1
        if self.steps == BAD_STEP:
            y = y.copy()
            y[self.row] = math.nan
            _poison(state, self.dims, self.row)
        return y, state


class Keep:
    """A publisher keeping a copy of every frame it is handed."""

    def __init__(self) -> None:
        self.frames: list[dict[str, Any]] = []

    def publish(self, frame: Frame) -> None:
        self.frames.append(
            {
                "index": frame.index,
                "local": frame.local_rotations.copy(),
                "world": frame.world_positions.copy(),
                "root": frame.root_position.copy(),
            }
        )

    def close(self) -> None:
        pass


def _engine(model: PretrainedModel, wav: Path, backend: Any, status: io.StringIO | None = None) -> tuple[Engine, Keep]:
    keep = Keep()
    generator = StreamingGenerator(model, "calm", backend=backend)
    engine = Engine(WavSource(str(wav), realtime=False), generator, stream_info(model, None), [keep], status=status)
    return engine, keep


def _finite(frames: list[dict[str, Any]]) -> bool:
    return all(np.isfinite(frame[key]).all() for frame in frames for key in ("local", "world", "root"))


def test_a_nan_pose_is_held_reported_once_and_the_motion_restarts(model, wav) -> None:
    clean = _engine(model, wav, make_step_backend(model))
    clean[0].run()
    status = io.StringIO()
    engine, keep = _engine(model, wav, NanOnce(model), status)
    summary = engine.run()
    assert len(keep.frames) == len(clean[1].frames) == summary.frames > BAD_STEP + 30
    assert [frame["index"] for frame in keep.frames] == list(range(len(keep.frames)))
    assert _finite(keep.frames)
    bad = BAD_STEP - 1
    np.testing.assert_array_equal(keep.frames[bad]["local"], keep.frames[bad - 1]["local"])  # the last good pose
    np.testing.assert_array_equal(keep.frames[bad - 1]["local"], clean[1].frames[bad - 1]["local"])
    later = np.stack([frame["local"] for frame in keep.frames[bad + 1 :]])
    assert np.abs(np.diff(later, axis=0)).max() > 1e-3  # moving again: the poisoned state was replaced
    assert summary.nonfinite_frames == 1 and "held the last good pose for 1 non-finite frames" in summary.text()
    assert status.getvalue().count("NaN or infinite") == 1


def test_only_the_avatar_with_the_nan_row_is_restarted(model, wav) -> None:
    backend = NanOnce(model, row=0)
    loop = FrameLoop()
    pairs = {name: _engine(model, wav, backend) for name in ("a", "b")}
    for name, (engine, _) in pairs.items():
        loop.join(name, engine)
    summaries = loop.run()
    alone = _engine(model, wav, make_step_backend(model))
    alone[0].run()
    assert summaries["a"].nonfinite_frames == 1 and summaries["b"].nonfinite_frames == 0
    assert _finite(pairs["a"][1].frames) and _finite(pairs["b"][1].frames)
    got = np.stack([frame["world"] for frame in pairs["b"][1].frames])
    want = np.stack([frame["world"] for frame in alone[1].frames])
    np.testing.assert_allclose(got, want, atol=1e-4)  # the other row never saw the NaN or the restart


def test_a_checkpoint_with_huge_style_vectors_is_refused(model, tmp_path) -> None:
    content = load_checkpoint(model.path)
    content["styles"]["calm"]["mu"] = [1e300] * len(content["styles"]["calm"]["mu"])  # finite, inf in float32
    save_checkpoint(tmp_path / "huge.pt", content)
    with pytest.raises(InputFileError, match=r"huge.pt: checkpoint style 'calm': mu or logvar holds NaN"):
        PretrainedModel.load(tmp_path / "huge.pt")


@pytest.mark.parametrize("temperature", [math.inf, math.nan, -1.0, 11.0])
def test_a_temperature_out_of_range_is_refused(model, temperature) -> None:
    with pytest.raises(GesturecastError, match="temperature must be"):
        StreamingGenerator(model, "calm", temperature=temperature)


def test_stream_temperature_inf_is_one_line(wav, capsys) -> None:
    assert main(["stream", "--wav", str(wav), "--fast", "--temperature", "inf"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--temperature must be a number from 0 to 10, got inf" in err, err
