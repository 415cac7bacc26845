"""Remote style controls name only the stream's styles: the model's and the clips of --style-dir, encoded at start.
A real WebSocket client against a real paced stream: a path (a FIFO, a large clip outside the folder) is refused
to that client alone and never opened, an allowed clip is switched to, and frames keep their 1/fps rhythm."""

from __future__ import annotations

import asyncio
import json
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from websockets.asyncio.client import connect

from gesturecast.model.core.errors import InputFileError
from gesturecast.model.geometry.bvh import write_bvh
from gesturecast.model.geometry.skeleton import Motion
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.stream.cli import main
from gesturecast.stream.live.session import SessionOptions, build_engine, load_style_dir
from gesturecast.stream.wire.ws_protocol import ProtocolError, parse_control
from helpers.browser import free_port
from helpers.ws import read_for

#: Paths of .bvh files opened by this process while `_WATCH` is set (an audit hook cannot be removed: it idles).
_OPENED: list[str] = []
_WATCH = threading.Event()


def _audit(event: str, args: tuple) -> None:
    if event == "open" and _WATCH.is_set() and isinstance(args[0], (str, bytes, os.PathLike)):
        path = os.fsdecode(args[0])
        if path.lower().endswith(".bvh"):
            _OPENED.append(path)


sys.addaudithook(_audit)


def write_clip(path: Path, model: PretrainedModel, frames: int, seed: int = 0, height: float = 100.0) -> Path:
    """A style clip on the model's full skeleton: the rest offsets, slow swings (random phases per joint), the root
    at `height`."""
    rng = np.random.default_rng(seed)
    skeleton = model.full_skeleton
    phases = rng.uniform(0, 2 * np.pi, size=(skeleton.num_joints, 3))
    seconds = np.arange(frames)[:, None, None] / model.fps
    axis = 0.1 * np.sin(2 * np.pi * seconds / 2.0 + phases)
    rotations = np.concatenate([np.ones((frames, skeleton.num_joints, 1)), axis], axis=-1)
    rotations /= np.linalg.norm(rotations, axis=-1, keepdims=True)
    positions = np.array(np.broadcast_to(skeleton.offsets, (frames, skeleton.num_joints, 3)))
    positions[:, 0, 1] = height
    write_bvh(path, Motion(skeleton, rotations, positions, model.fps))
    return path


@pytest.fixture(scope="module")
def model() -> PretrainedModel:
    return PretrainedModel.load("default")


@pytest.fixture(scope="module")
def files(model: PretrainedModel, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The allowed folder (wave.bvh, sway.bvh), a 2 MB clip outside it and a FIFO named like a clip."""
    root = tmp_path_factory.mktemp("styles")
    allowed = root / "allowed"
    allowed.mkdir()
    write_clip(allowed / "wave.bvh", model, 60, seed=1)
    write_clip(allowed / "sway.bvh", model, 60, seed=2)
    big = write_clip(root / "big.bvh", model, 3000, seed=3)
    fifo = root / "pipe.bvh"
    os.mkfifo(fifo)
    return {"allowed": allowed, "big": big, "fifo": fifo, "operator": write_clip(root / "mine.bvh", model, 60, 4)}


async def _session(port: int, sends: list[dict], watch_s: float) -> tuple[dict, list, list[float], list[dict]]:
    """One client (hello, then each control in turn) and a bystander; returns the hello, every text message the
    client got, the gaps between its frames while the controls went out, and the bystander's text messages."""
    url = f"ws://127.0.0.1:{port}/"
    async with connect(url, open_timeout=10) as client, connect(url, open_timeout=10) as bystander:
        hello = json.loads(await client.recv())
        await bystander.recv()
        for message in sends:
            await client.send(json.dumps(message))
        texts, arrivals = await read_for(client, watch_s)
        seen = []
        end = time.monotonic() + 0.5  # it has been receiving all along: what it got is queued
        while time.monotonic() < end:
            try:
                message = await asyncio.wait_for(bystander.recv(), timeout=0.2)
            except TimeoutError:
                break
            if isinstance(message, str):
                seen.append(json.loads(message))
    return hello, texts, list(np.diff(arrivals)), seen


def test_remote_controls_name_only_allowed_styles_and_never_open_a_file(model, files, data_dir) -> None:
    options = SessionOptions(
        model="default",
        style=str(files["operator"]),
        wav=str(data_dir / "speech" / "arctic_a0007.wav"),
        loop=True,
        ws=f"127.0.0.1:{free_port()}",
        style_dir=str(files["allowed"]),
        static_dir=None,
    )
    engine, endpoints = build_engine(options, status=None)
    port = int(endpoints.ws_url.rsplit(":", 1)[1].strip("/"))
    stop = threading.Event()
    runner = threading.Thread(target=engine.run, kwargs={"stop": stop}, daemon=True)
    server = engine.publishers[0]
    sends = [
        {"type": "style", "name": str(files["fifo"])},
        {"type": "style", "name": str(files["big"])},
        {"type": "blend", "name": str(files["big"]), "weight": 0.5},
        {"type": "style", "name": "wave"},
        {"type": "variation", "seed": 3, "temperature": 1.0},
    ]
    _WATCH.set()
    try:
        runner.start()
        hello, texts, gaps, seen = asyncio.run(_session(port, sends, watch_s=2.0))
    finally:
        _WATCH.clear()
        stop.set()
        runner.join(10)
    assert not runner.is_alive()
    assert hello["styles"] == [*model.styles, "sway", "wave"]
    errors = [text for text in texts if text["type"] == "error"]
    assert len(errors) == 3 and all("unknown style" in error["message"] for error in errors)
    assert not any(str(files["big"]) in json.dumps(text) or "pipe" in json.dumps(text) for text in texts + seen)
    assert {"type": "style", "name": "wave"} in texts and {"type": "style", "name": "wave"} in seen
    assert not any(text["type"] == "error" for text in seen)  # refusals go to the sender only
    assert _OPENED == []  # no clip, allowed or not, and no FIFO was opened while streaming
    assert len(gaps) >= 40 and max(gaps) < 0.3, f"frames stalled for {max(gaps):.3f} s"
    assert server.stats.styles_refused == 3
    assert engine.summary.controls_applied == 2 and engine.summary.nonfinite_frames == 0


def test_style_dir_names_clips_by_stem_and_refuses_bad_folders(model, files, tmp_path) -> None:
    assert load_style_dir(model, str(files["allowed"])) == ("sway", "wave")
    assert np.isfinite(model.clips["wave"][0]).all()
    with pytest.raises(InputFileError, match="no .bvh clips"):
        load_style_dir(model, str(tmp_path))
    write_clip(tmp_path / "calm.bvh", model, 10)
    with pytest.raises(InputFileError, match="calm.bvh: style clip name 'calm' is already one of the model's"):
        load_style_dir(model, str(tmp_path))
    (tmp_path / "calm.bvh").unlink()
    write_clip(tmp_path / "huge.bvh", model, 30, height=1e300)
    with pytest.raises(InputFileError, match="huge.bvh: style clip values are absurd"):
        load_style_dir(model, str(tmp_path))


@pytest.mark.parametrize("temperature", ["1e400", "-1e400", "10.5"])
def test_a_variation_temperature_beyond_range_is_refused(temperature: str) -> None:
    with pytest.raises(ProtocolError, match=r"temperature must be a number in \[0.0, 10.0\]"):
        parse_control('{"type": "variation", "seed": 1, "temperature": ' + temperature + "}")


def test_stream_with_a_bad_style_dir_is_one_line(data_dir, tmp_path, capsys) -> None:
    wav = str(data_dir / "speech" / "arctic_a0007.wav")
    assert main(["stream", "--wav", wav, "--fast", "--duration", "0.2", "--style-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{tmp_path}: --style-dir holds no .bvh clips" in err, err
