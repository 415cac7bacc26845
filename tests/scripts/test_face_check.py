"""scripts/face_check.py on half a minute of the ARCTIC clips: the figures it prints meet the face's targets, and a
bad option is one line and exit code 2."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from gesturecast.model.features.audio_io import load_audio
from helpers.data import DATA

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

import face_check  # noqa: E402


def test_the_figures_meet_the_targets() -> None:
    text = "\n".join(face_check.measure(DATA / "speech", 0.5, 160, 0))
    print(text)
    figure = {
        name: float(re.search(pattern, text).group(1))
        for name, pattern in {
            "r": r"r = ([\d.]+)",
            "shut": r"max ([\d.]+) \(target <= 0.05\)",
            "accuracy": r"accuracy ([\d.]+)",
            "zigzag": r"zigzag share ([\d.]+);",
            "blink_min": r"min ([\d.]+) s",
        }.items()
    }
    assert figure["r"] >= 0.6 and figure["shut"] <= 0.05 and figure["accuracy"] >= 0.4
    assert figure["zigzag"] < 0.03 and figure["blink_min"] >= 0.3


def test_a_recording_of_its_own_meets_the_mouth_targets(tmp_path: Path) -> None:
    """The --wav mode on a recording made of the two ARCTIC clips with a second of quiet between them, its pause
    found by its energy (the ZEGGS takes are measured the same way: docs/face.md)."""
    first, second = (load_audio(DATA / "speech" / f"arctic_a000{k}.wav") for k in (7, 9))
    quiet = np.random.default_rng(0).normal(0.0, 1e-4, 16000).astype(np.float32)
    wav = tmp_path / "two.wav"
    sf.write(wav, np.concatenate([first, quiet, second]), 16000)
    text = "\n".join(face_check.measure_recording(wav, None, 160, 0))
    r = float(re.search(r"r = ([\d.]+)", text).group(1))
    shut = float(re.search(r"max ([\d.]+) \(target <= 0.05\)", text).group(1))
    assert r >= 0.6 and shut <= 0.05


@pytest.mark.parametrize("argv", [["--minutes", "0"], ["--speech", "/nonexistent"], ["--minutes", "nan"]])
def test_bad_input_is_one_line_and_exit_2(argv: list[str], monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    monkeypatch.setattr(sys, "argv", ["face_check.py", *argv])
    assert face_check.main() == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
