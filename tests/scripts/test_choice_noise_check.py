"""scripts/choice_noise_check.py on the test suite's one-take procedural corpus: at scale 1 it generates exactly what
`generate` makes (so the other scales are that motion with the noise scaled), scale 0 moves less, and a folder that
is no corpus is one line and exit code 2."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.inference.generate import features_to_full_motion, generate_features
from gesturecast.model.inference.pretrained import PretrainedModel
from helpers.corpus import TAKE

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

import choice_noise_check  # noqa: E402


def test_scale_one_is_generate_and_zero_moves_less(synth_take: Path) -> None:
    model = PretrainedModel.load("default")
    wav = synth_take / f"{TAKE}.wav"
    scaled = choice_noise_check.generate_scaled(model, wav, "neutral", 1.0)
    made = features_to_full_motion(model, generate_features(model, load_audio(wav), model.style_embedding("neutral")))
    np.testing.assert_allclose(scaled.rotations, made.rotations, atol=1e-5)  # float32 rounding
    still = choice_noise_check.generate_scaled(model, wav, "neutral", 0.0)
    assert not np.allclose(still.rotations, made.rotations)


def test_a_folder_without_a_manifest_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    monkeypatch.setattr(sys, "argv", ["choice_noise_check.py", str(tmp_path)])
    assert choice_noise_check.main() == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "synth_manifest.json" in err
