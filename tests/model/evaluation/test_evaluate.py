"""A tiny end-to-end synth -> prepare -> train -> `gesturecast evaluate --quick` run: every section of the report,
the JSON keys, the plots, and one-line errors for bad inputs."""

from __future__ import annotations

import json
import shutil

import pytest

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.evaluation.region import held_out_styles
from gesturecast.model.synth.style import AXES
from helpers.png import read_png
from helpers.prerequisites import missing

REPORT_KEYS = {
    "model",
    "data",
    "corpus",
    "region",
    "style_fidelity",
    "timing",
    "diversity",
    "stability",
    "style_projection",
    "humanlike",
    "real_speech",
    "targets",
}
TIMING_KEYS = {
    "takes",
    "bc_generated",
    "bc_ground_truth",
    "bc_ratio",
    "bc_ground_truth_mismatched_audio",
    "bc_every_minimum",
    "hellinger_hand_speed",
    "hand_speed_mean",
    "hand_speed_histogram",
    "acceleration",
    "jerk",
}
STAT_KEYS = {
    "statistic",
    "r_all",
    "r_held_out",
    "r_outside",
    "r_vs_exemplar",
    "r_exemplar_truth",
    "mean_truth",
    "mean_generated",
}


@pytest.fixture(scope="module")
def tiny_split(tmp_path_factory):
    """Six 10 s synth takes (three explicit styles inside the held-out region, each twice), prepared, and a
    3-step model of the default config trained on them."""
    import torch

    from gesturecast.model.nets.config import load_config
    from gesturecast.model.synth.corpus import CUSTOM_LABEL, synthesize_corpus
    from gesturecast.model.synth.speech import Espeak
    from gesturecast.model.training.prepare import PrepareOptions, prepare_dataset
    from gesturecast.model.training.train import train, with_overrides

    try:
        Espeak()
    except GesturecastError as exc:
        missing(f"espeak-ng is missing or unusable, so the synthesiser cannot run: {exc}")
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("evaluate")
    styles = held_out_styles("height>0.7,extent<0.4", 3, seed=4)
    synthesize_corpus(root / "corpus", 1.0, seed=5, take_seconds=10.0, workers=1, show_progress=False, styles=styles)
    manifest = json.loads((root / "corpus" / "synth_manifest.json").read_text())["takes"]
    assert [t["style_label"] for t in manifest.values()] == [CUSTOM_LABEL] * 6
    for i, take in enumerate(manifest.values()):
        assert take["style"] == pytest.approx(styles[i % 3].as_dict(), abs=1e-4)
    cfg = load_config("default")
    prepare_dataset(
        "folder", root / "corpus", root / "prepared", cfg.data, PrepareOptions(min_hand_speed=2.0, workers=1)
    )
    cfg = with_overrides(
        cfg, batch=4, window=32, style_min=32, style_max=48, log_every=1, checkpoint_every=3, choice_prior_windows=64
    )
    model = train(cfg, root / "prepared", root / "run", max_steps=3)
    speech = root / "speech"
    speech.mkdir()
    shutil.copy(root / "corpus" / "synth_0000.wav", speech / "clip.wav")
    return root, model


def test_evaluate_quick_end_to_end(tiny_split, capsys):
    from gesturecast.stream.cli import main

    root, model = tiny_split
    out = root / "report.json"
    code = main(
        [
            "evaluate",
            "--model",
            str(model),
            "--data",
            str(root / "prepared"),
            "--corpus",
            str(root / "corpus"),
            "--quick",
            "--stability-minutes",
            "1",
            "--json",
            str(out),
            "--plots",
            str(root / "plots"),
            "--real-speech",
            str(root / "speech"),
        ]
    )
    printed = capsys.readouterr().out
    assert code == 0
    assert "style fidelity" in printed and "BC ratio" in printed and "targets met" in printed
    report = json.loads(out.read_text())
    assert set(report) == REPORT_KEYS
    fidelity = report["style_fidelity"]
    assert fidelity["takes"] == 6 and fidelity["held_out_takes"] == 6
    assert set(fidelity["statistics"]) == set(AXES)
    assert all(set(s) == STAT_KEYS for s in fidelity["statistics"].values())
    draws = fidelity["draws"]  # --quick: the statistics of two draws of the choices averaged per take
    assert draws["draws"] == 2 and set(draws["r_all"]) == set(AXES) and "r all, mean of 2 draws" in printed
    single = {a: s["r_all"] for a, s in fidelity["statistics"].items()}
    assert any(abs(draws["r_all"][a] - single[a]) > 1e-6 for a in AXES)  # the second draw chose otherwise
    assert all(p["exemplar_style_distance"] == pytest.approx(0.0, abs=1e-3) for p in fidelity["per_take"])
    assert all(p["exemplar"] != p["name"] for p in fidelity["per_take"])
    assert set(report["timing"]["all"]) == TIMING_KEYS and set(report["timing"]["held_out"]) == TIMING_KEYS
    assert report["diversity"]["variations"] == 3 and report["diversity"]["takes"] == 4
    assert report["stability"]["minutes"] == pytest.approx(1.0) and report["stability"]["finite"] is True
    assert report["stability"]["hellinger_between_seeds"] > 0  # the default config draws choices: seeds differ
    assert "two seeds' minute 1 (no drift)" in printed
    assert len(report["style_projection"]["points"]) == 6
    assert report["real_speech"]["files"] == ["clip.wav"] and report["real_speech"]["ratio"] > 0
    assert set(report["targets"]) == {
        "style_r_all",
        "style_r_held_out",
        "bc_ratio",
        "hellinger_hand_speed",
        "stability",
        "humanlike",
        "real_speech_ratio",
    }
    human = report["humanlike"]
    assert human["takes"] == 6 and set(human["truth"]) == set(human["generated"])
    assert -1.0 <= human["truth"]["lr_height_corr"] <= 1.0 and human["truth"]["head_speed"] > 0
    assert "human-likeness over 6 takes" in printed
    for name in ("style_fidelity.png", "style_pca.png", "speed_profile.png", "stability.png"):
        image = read_png((root / "plots" / name).read_bytes())
        assert image.shape[0] > 100 and (image != 255).any()


def test_evaluate_bad_inputs_are_one_line_errors(tiny_split, capsys):
    from gesturecast.stream.cli import main

    root, model = tiny_split
    assert main(["evaluate", "--model", str(model), "--data", str(root / "prepared")]) == 2
    assert "one --corpus per --data" in capsys.readouterr().err
    assert (
        main(
            [
                "evaluate",
                "--model",
                str(model),
                "--data",
                str(root / "prepared"),
                "--corpus",
                str(root / "speech"),
                "--quick",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "not a `gesturecast synth` corpus" in err and len(err.strip().splitlines()) == 1
    assert (
        main(
            [
                "evaluate",
                "--model",
                str(model),
                "--data",
                str(root / "prepared"),
                "--corpus",
                str(root / "corpus"),
                "--region",
                "size<3",
            ]
        )
        == 2
    )
    assert "--region" in capsys.readouterr().err


def test_the_stability_run_compares_minutes_with_the_same_audio_and_the_same_choices(tiny_split):
    """The choices loop with the audio, so the compared minute differs from the first only by what the stream's
    state carries over (drift), far less than two seeds' draws of the same minute differ."""
    import numpy as np

    from gesturecast.model.evaluation.stability import stability
    from gesturecast.model.inference.pretrained import PretrainedModel

    _, path = tiny_split
    model = PretrainedModel.load(path)
    rng = np.random.default_rng(0)
    minute = int(60 * model.fps)
    audio = [model.audio_norm.mean + model.audio_norm.std * rng.standard_normal((minute, model.audio_norm.mean.size))]
    embeddings = np.stack([model.style_embedding(name) for name in list(model.styles)[:2]])
    report = stability(model, audio, embeddings, minutes=3.0)
    assert report["loop_minutes"] == 1 and report["compared_minute"] == 2 and report["same_audio"]
    assert report["hellinger_first_same_audio"] < 0.5 * report["hellinger_between_seeds"]
    latents = model.choice_latents(3, 3 * minute, embeddings[0], repeat_every=minute)
    np.testing.assert_array_equal(latents[minute + 30 : 2 * minute], latents[30:minute])  # draws come round again
    assert not np.array_equal(latents[minute], latents[minute - 1])  # crossfaded in, as any new draw
    with pytest.raises(GesturecastError, match="whole number of 30-frame segments"):
        model.choice_latents(3, 100, embeddings[0], repeat_every=45)
