"""Reading `torch.save` archives without torch: every tensor kind a checkpoint holds comes back as the same numpy
values, and an archive that carries code is refused without running it."""

from __future__ import annotations

import os
import zipfile
from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest
import torch

from gesturecast.model.core.errors import InputFileError
from gesturecast.model.inference.pretrained import default_model_path
from gesturecast.model.nets.checkpoint import load_checkpoint, save_checkpoint
from gesturecast.model.nets.torch_archive import read_torch_archive


def _read(path: Path) -> object:
    with zipfile.ZipFile(path) as archive:
        return read_torch_archive(archive)


def test_tensors_of_every_kind_come_back_as_their_values(tmp_path: Path) -> None:
    base = torch.arange(24, dtype=torch.float32).reshape(4, 6)
    tensors = {
        "float32": torch.randn(3, 5),
        "float64": torch.randn(7, dtype=torch.float64),
        "float16": torch.randn(4).half(),
        "int64": torch.arange(-3, 9),
        "int32": torch.arange(5, dtype=torch.int32),
        "uint8": torch.arange(250, 256, dtype=torch.uint8),
        "bool": torch.tensor([True, False, True]),
        "scalar": torch.tensor(2.5),
        "empty": torch.zeros(0, 3),
        "transposed": base.t(),  # a non-contiguous view: strides, not the storage order
        "slice": base[1:3, 2:5],  # an offset into a storage another tensor shares
        "whole": base,
    }
    path = tmp_path / "kinds.pt"
    torch.save({"tensors": OrderedDict(tensors), "plain": [1, 2.5, "x", None, (True,)]}, path)
    got = _read(path)
    assert got["plain"] == [1, 2.5, "x", None, (True,)]
    assert isinstance(got["tensors"], OrderedDict) and list(got["tensors"]) == list(tensors)
    for name, tensor in tensors.items():
        value = got["tensors"][name]
        assert isinstance(value, np.ndarray) and value.dtype == tensor.numpy().dtype, name
        np.testing.assert_array_equal(value, tensor.numpy(), err_msg=name)
        assert value.flags.writeable and value.flags.c_contiguous, name


def test_the_shipped_checkpoint_reads_as_torch_reads_it() -> None:
    ours = load_checkpoint(default_model_path())["state_dict"]
    theirs = torch.load(default_model_path(), weights_only=True)["state_dict"]
    assert list(ours) == list(theirs)
    for name, tensor in theirs.items():
        np.testing.assert_array_equal(ours[name], tensor.numpy(), err_msg=name)


class _Payload:
    """What a hostile checkpoint would hold: unpickling it would create `marker` (it runs os.mkdir)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str]]:
        return os.mkdir, (str(self.marker),)


def test_a_checkpoint_that_carries_code_is_refused_and_never_run(tmp_path: Path) -> None:
    content = load_checkpoint(default_model_path())
    marker = tmp_path / "ran"
    content["data"]["payload"] = _Payload(marker)
    path = tmp_path / "hostile.pt"
    save_checkpoint(path, {k: v for k, v in content.items() if k not in ("format", "version")})
    with pytest.raises(InputFileError, match=r"hostile.pt: refused: the checkpoint holds pickled objects"):
        load_checkpoint(path)
    assert not marker.exists()


def test_a_file_that_is_no_archive_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "legacy.pt"
    path.write_bytes(b"\x80\x02not a zip archive at all")
    with pytest.raises(InputFileError, match=r"legacy.pt: corrupt or not a gesturecast checkpoint \(not a zip"):
        load_checkpoint(path)
