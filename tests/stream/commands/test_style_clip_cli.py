"""`generate --style CLIP.bvh` with clips on other skeletons: a Mixamo clip is retargeted onto the model's skeleton,
and a skeleton no shipped map covers is one line naming the file and the joints, exit code 2, no traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.stream.cli import main


def test_a_mixamo_clip_styles_the_default_model(data_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "mixamo_styled.bvh"
    argv = ["generate", "--style", str(data_dir / "bvh/test_freebvh.bvh")]
    assert main(argv + ["--wav", str(data_dir / "speech/arctic_a0009.wav"), "--out", str(out)]) == 0
    assert read_bvh(out).num_frames > 60


def test_a_skeleton_no_map_covers_is_one_line(data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    clip = data_dir / "bvh/test_mocapbank.bvh"
    out = tmp_path / "never.bvh"
    argv = ["generate", "--style", str(clip), "--wav", str(data_dir / "speech/arctic_a0009.wav"), "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert f"{clip}: style clip skeleton lacks joints the model needs: Spine, UpperChest" in err
    assert "no skeleton map covers it (shipped: humanoid, mixamo, zeggs;" in err
    assert not out.exists()
