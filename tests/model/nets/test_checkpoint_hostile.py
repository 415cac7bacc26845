"""Damaged and doctored checkpoints, each a modified copy of the shipped default.pt saved in tmp_path, are
refused with one InputFileError naming the file; the unmodified copy still loads."""

from __future__ import annotations

import copy
import struct
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import torch

from gesturecast.model.core.errors import InputFileError
from gesturecast.model.inference.pretrained import PretrainedModel, default_model_path
from gesturecast.model.nets.checkpoint import load_checkpoint, save_checkpoint


@pytest.fixture(scope="module")
def content() -> dict[str, Any]:
    """default.pt's content without its format tags (save_checkpoint adds them)."""
    loaded = torch.load(default_model_path(), map_location="cpu", weights_only=True)
    return {k: v for k, v in loaded.items() if k not in ("format", "version")}


def _refused(path: Path, problem: str) -> None:
    with pytest.raises(InputFileError) as caught:
        load_checkpoint(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: ") and problem in message and "\n" not in message, message


def test_an_unmodified_copy_loads(tmp_path: Path, content: dict[str, Any]) -> None:
    save_checkpoint(tmp_path / "copy.pt", content)
    assert PretrainedModel.load(tmp_path / "copy.pt").fps == content["data"]["fps"]


def test_a_bit_flip_inside_a_tensor_is_refused(tmp_path: Path, content: dict[str, Any]) -> None:
    path = tmp_path / "flipped.pt"
    save_checkpoint(path, content)
    with zipfile.ZipFile(path) as archive:
        member = max(archive.infolist(), key=lambda info: info.file_size)
    raw = bytearray(path.read_bytes())
    name_length, extra_length = struct.unpack("<HH", raw[member.header_offset + 26 : member.header_offset + 30])
    data_start = member.header_offset + 30 + name_length + extra_length
    raw[data_start + member.file_size // 2] ^= 0x10
    path.write_bytes(bytes(raw))
    assert torch.load(path, weights_only=True)["format"] == "gesturecast-checkpoint"  # torch alone does not notice
    _refused(path, f"{member.filename} fails its checksum")


def _with_data(**changes: Any) -> Callable[[dict[str, Any]], None]:
    return lambda c: c["data"].update(changes)


def _first_weight(value: float) -> Callable[[dict[str, Any]], None]:
    def change(c: dict[str, Any]) -> None:
        name = next(iter(c["state_dict"]))
        c["state_dict"][name] = c["state_dict"][name].clone().flatten().index_fill(0, torch.tensor([0]), value)

    return change


def _first_style(key: str, value: float) -> Callable[[dict[str, Any]], None]:
    return lambda c: next(iter(c["styles"].values()))[key].__setitem__(0, value)


DOCTORED = [
    ("fps-huge", _with_data(fps=1e9), "data.fps is 1000000000.0"),
    ("fps-zero", _with_data(fps=0), "data.fps is 0"),
    ("fps-text", _with_data(fps="30"), "data.fps is '30'"),
    ("fps-nan", _with_data(fps=float("nan")), "data.fps is nan"),
    ("pose-dim-negative", lambda c: c.update(pose_dim=-3), "pose_dim is -3"),
    ("weight-nan", _first_weight(float("nan")), "holds NaN or infinite values"),
    ("weight-inf", _first_weight(float("inf")), "holds NaN or infinite values"),
    ("style-mu-nan", _first_style("mu", float("nan")), "mu holds NaN or infinite values"),
    ("style-logvar-inf", _first_style("logvar", float("inf")), "logvar holds NaN or infinite values"),
    ("style-text", lambda c: next(iter(c["styles"].values())).update(mu="abc"), "is not a list of numbers"),
    ("std-zero", lambda c: c["normalizers"]["motion"]["std"].__setitem__(0, 0.0), "std holds a zero or negative"),
    ("rest-pose-nan", lambda c: c["data"]["rest_pose"].__setitem__(0, float("nan")), "data.rest_pose holds NaN"),
]


@pytest.mark.parametrize(("name", "change", "problem"), DOCTORED, ids=[row[0] for row in DOCTORED])
def test_doctored_numbers_are_refused(
    tmp_path: Path, content: dict[str, Any], name: str, change: Callable[[dict[str, Any]], None], problem: str
) -> None:
    doctored = copy.deepcopy(content)
    change(doctored)
    path = tmp_path / f"{name}.pt"
    save_checkpoint(path, doctored)
    _refused(path, problem)
