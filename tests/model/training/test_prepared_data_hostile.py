"""Bad input around prepared data: `prepare` skips a broken take (one line on stderr) and prepares the rest;
damaged prepared folders, made here from a valid one (the shipped model's skeleton and statistics, random
features), are refused with one InputFileError naming the file, before training starts."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import soundfile as sf
import torch

from gesturecast.model.core.errors import InputFileError
from gesturecast.model.features.motion_features import FeatureLayout
from gesturecast.model.geometry.bvh import write_bvh
from gesturecast.model.geometry.rotations import euler_to_quat, quat_identity
from gesturecast.model.geometry.skeleton import Motion, Skeleton
from gesturecast.model.inference.pretrained import default_model_path
from gesturecast.model.training.dataset import MANIFEST, PreparedData, write_manifest
from gesturecast.stream.cli import main

FRAMES = 200


@pytest.fixture(scope="module")
def valid(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A two-take prepared folder as `prepare` writes it."""
    content = torch.load(default_model_path(), map_location="cpu", weights_only=True)
    root = tmp_path_factory.mktemp("prepared") / "data"
    (root / "shards").mkdir(parents=True)
    dim = FeatureLayout.from_dict(content["data"]["layout"]).dim
    rng = np.random.default_rng(0)
    takes = []
    for name in ("a", "b"):
        np.savez_compressed(
            root / f"shards/{name}.npz",
            audio=rng.normal(size=(FRAMES, 81)).astype(np.float32),
            motion=rng.normal(size=(FRAMES, dim)).astype(np.float32),
        )
        takes.append(
            {
                "name": name,
                "style": "neutral",
                "shard": f"shards/{name}.npz",
                "frames": FRAMES,
                "segments": [[0, 150], [160, FRAMES]],
            }
        )
    write_manifest(
        root,
        {
            "fps": 30,
            "skeleton": content["skeleton"],
            "full_skeleton": content["data"]["full_skeleton"],
            "layout": content["data"]["layout"],
            "normalizers": content["normalizers"],
            "world_scales": {"position": 10.0, "velocity": 50.0},
            "takes": takes,
        },
    )
    return root


def _take_files(folder: Path, name: str, skeleton: Skeleton, frames: int, rng: np.random.Generator) -> None:
    """NAME.bvh (rest pose, waving arms) and NAME.wav (noise: speech to the energy VAD) of the same length."""
    rotations = np.broadcast_to(quat_identity((1, 1)), (frames, skeleton.num_joints, 4)).copy()
    positions = np.broadcast_to(skeleton.offsets, (frames, skeleton.num_joints, 3)).copy()
    wave = np.stack([np.zeros(frames), np.zeros(frames), 0.6 * np.sin(np.arange(frames) / 3)], axis=-1)
    for arm in ("LeftUpperArm", "RightUpperArm"):
        rotations[:, skeleton.index(arm)] = euler_to_quat(wave, "XYZ")
    write_bvh(folder / f"{name}.bvh", Motion(skeleton, rotations, positions, 30.0))
    sf.write(folder / f"{name}.wav", rng.normal(0, 0.1, frames * 16000 // 30).astype(np.float32), 16000)


def test_prepare_skips_a_broken_take_and_prepares_the_good_ones(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    content = torch.load(default_model_path(), map_location="cpu", weights_only=True)
    skeleton = Skeleton.from_dict(content["data"]["full_skeleton"])
    src, rng = tmp_path / "src", np.random.default_rng(0)
    src.mkdir()
    for name in ("good_a", "good_b"):
        _take_files(src, name, skeleton, 120, rng)
    _take_files(src, "one_frame", skeleton, 1, rng)  # a take too short to have a velocity
    rc = main(
        [
            "prepare",
            str(src),
            "--format",
            "folder",
            "--out",
            str(tmp_path / "out"),
            "--config",
            "default",
            "--min-hand-speed",
            "0",
            "--workers",
            "1",
        ]
    )
    err = capsys.readouterr().err
    skips = [line for line in err.splitlines() if line.startswith("skipped")]
    assert rc == 1 and skips == [
        f"skipped one_frame: {src / 'one_frame.bvh'}: 1 frame(s) at 30 fps: a take needs at least 2"
    ], err
    manifest = json.loads((tmp_path / "out" / MANIFEST).read_text())
    assert [t["name"] for t in manifest["takes"]] == ["good_a", "good_b"]
    assert [s["name"] for s in manifest["skipped"]] == ["one_frame"]
    assert len(PreparedData.load(tmp_path / "out").takes) == 2


def _copy(valid: Path, tmp_path: Path) -> Path:
    root = tmp_path / "data"
    shutil.copytree(valid, root)
    return root


def _edit_manifest(change: Callable[[dict[str, Any]], None]) -> Callable[[Path], Path]:
    def edit(root: Path) -> Path:
        manifest = json.loads((root / MANIFEST).read_text())
        change(manifest)
        (root / MANIFEST).write_text(json.dumps(manifest))
        return root / MANIFEST

    return edit


def _truncate(root: Path) -> Path:
    shard = root / "shards/a.npz"
    shard.write_bytes(shard.read_bytes()[:300])
    return shard


def _nan_shard(root: Path) -> Path:
    shard = root / "shards/b.npz"
    with np.load(shard) as arrays:
        motion, audio = arrays["motion"].copy(), arrays["audio"]
    motion[5, 3] = np.nan
    np.savez_compressed(shard, audio=audio, motion=motion)
    return shard


def _narrow_shard(root: Path) -> Path:
    shard = root / "shards/a.npz"
    np.savez_compressed(shard, audio=np.zeros((FRAMES, 81), np.float32), motion=np.zeros((FRAMES, 7), np.float32))
    return shard


def _fifo_shard(root: Path) -> Path:
    shard = root / "shards/a.npz"
    shard.unlink()
    os.mkfifo(shard)
    return shard


def _take(key: str, value: Any) -> Callable[[dict[str, Any]], None]:
    return lambda m: m["takes"][0].__setitem__(key, value)


HOSTILE = [
    ("truncated-shard", _truncate, "unreadable shard"),
    ("nan-shard", _nan_shard, "motion holds NaN or infinite values"),
    ("narrow-shard", _narrow_shard, "expected (frames, "),
    ("fifo-shard", _fifo_shard, "shard missing or not a regular file"),
    ("no-takes", _edit_manifest(lambda m: m.pop("takes")), "manifest lacks takes"),
    ("no-layout", _edit_manifest(lambda m: m.pop("layout")), "manifest lacks layout"),
    ("empty-takes", _edit_manifest(lambda m: m.update(takes=[])), "the dataset holds no takes"),
    ("fps-text", _edit_manifest(lambda m: m.update(fps="30")), "fps is '30'"),
    ("fps-zero", _edit_manifest(lambda m: m.update(fps=0)), "fps is 0"),
    ("segment-past-end", _edit_manifest(_take("segments", [[0, FRAMES + 50]])), "segment [0, 250]"),
    ("segment-empty", _edit_manifest(_take("segments", [[40, 40]])), "segment [40, 40]"),
    ("segment-negative", _edit_manifest(_take("segments", [[-5, 40]])), "segment [-5, 40]"),
    ("segment-text", _edit_manifest(_take("segments", [["0", "9"]])), "segment ['0', '9']"),
    ("no-segments", _edit_manifest(_take("segments", [])), "take 'a' has no segments"),
    ("take-without-shard", _edit_manifest(lambda m: m["takes"][0].pop("shard")), "takes[0] needs name, style"),
    ("shard-outside", _edit_manifest(_take("shard", "../../x.npz")), "lies outside the dataset folder"),
    ("std-zero", _edit_manifest(lambda m: m["normalizers"]["audio"]["std"].__setitem__(0, 0)), "zero or negative"),
    ("scales-text", _edit_manifest(lambda m: m.update(world_scales={"position": "x"})), "world_scales needs"),
]


def test_the_valid_folder_loads(valid: Path) -> None:
    data = PreparedData.load(valid)
    assert [t.name for t in data.takes] == ["a", "b"] and data.takes[1].segments == ((0, 150), (160, FRAMES))


@pytest.mark.parametrize(("name", "damage", "problem"), HOSTILE, ids=[row[0] for row in HOSTILE])
def test_damaged_folders_are_refused_naming_the_file(
    valid: Path, tmp_path: Path, name: str, damage: Callable[[Path], Path], problem: str
) -> None:
    named = damage(_copy(valid, tmp_path))
    with pytest.raises(InputFileError) as caught:
        PreparedData.load(tmp_path / "data")
    message = str(caught.value)
    assert message.startswith(f"{named}: ") and problem in message and "\n" not in message, message


def test_train_prints_one_line_and_exits_2(valid: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    shard = _nan_shard(_copy(valid, tmp_path))
    rc = main(
        [
            "train",
            "--config",
            "small",
            "--data",
            str(tmp_path / "data"),
            "--out",
            str(tmp_path / "run"),
            "--max-steps",
            "1",
            "--threads",
            "1",
        ]
    )
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.count("\n") == 0 and f"{shard}: motion holds NaN" in err, err
    assert not (tmp_path / "run").exists()
