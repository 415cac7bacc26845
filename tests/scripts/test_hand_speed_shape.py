"""scripts/hand_speed_shape.py: sharp strokes between dead holds and broad strokes over a drifting hand read apart
(width, still share, median), a real synth take reads through the human-likeness table's speed, and a missing
file is one line and exit code 2."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from gesturecast.model.features.humanlike import FPS
from helpers.corpus import TAKE

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

import hand_speed_shape  # noqa: E402


def _bumps(width_s: float, floor: float, seconds: float = 20.0, every_s: float = 1.0) -> np.ndarray:
    """A speed curve (cm/s): Gaussian strokes of 100 cm/s, `width_s` wide at half height, every second, on `floor`."""
    t = np.arange(int(seconds * FPS)) / FPS
    sigma = width_s / (2.0 * np.sqrt(2.0 * np.log(2.0)))
    centres = np.arange(0.5, seconds, every_s)
    return floor + 100.0 * np.exp(-0.5 * ((t[:, None] - centres[None]) / sigma) ** 2).sum(axis=1)


def test_sharp_strokes_on_dead_holds_read_apart_from_broad_strokes_on_drift() -> None:
    sharp = hand_speed_shape.speed_shape(_bumps(0.12, 0.0))
    broad = hand_speed_shape.speed_shape(_bumps(0.3, 15.0))
    assert sharp["peak_width_s"] == pytest.approx(0.12, abs=0.02)
    assert broad["peak_width_s"] == pytest.approx(0.3, abs=0.03)
    assert sharp["peaks_per_s"] == pytest.approx(1.0, abs=0.06) and broad["peaks_per_s"] == pytest.approx(1.0, abs=0.06)
    assert sharp["still_percent"] > 70.0 and broad["still_percent"] == 0.0
    assert sharp["median"] < 1.0 < 15.0 < broad["median"]


def test_a_synth_take_and_a_missing_file(synth_take: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    speed = hand_speed_shape.take_speed(synth_take / f"{TAKE}.bvh")
    shape = hand_speed_shape.speed_shape(speed)
    assert 5.0 < shape["mean"] < 150.0 and 0.0 < shape["peaks_per_s"] < 5.0
    monkeypatch.setattr(sys, "argv", ["hand_speed_shape.py", str(synth_take / f"{TAKE}.bvh")])
    assert hand_speed_shape.main() == 0
    assert TAKE in capsys.readouterr().out
    monkeypatch.setattr(sys, "argv", ["hand_speed_shape.py", str(synth_take / "missing.bvh")])
    assert hand_speed_shape.main() == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "missing.bvh" in err and "no such file" in err
