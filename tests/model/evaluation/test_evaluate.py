"""Evaluation metrics on hand-made motion with known answers, the PNG writer, and a tiny end-to-end
synth -> prepare -> train -> evaluate --quick run."""

from __future__ import annotations

import json
import math
import shutil
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from helpers.prerequisites import missing

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.evaluation.evaluate import (
    AXES, EvalTake, beat_consistency, choose_exemplars, derivative_magnitude, hand_beat_consistency, held_out_styles,
    in_region, pairwise_spread, parse_region, pca_2d, pearson_r, real_speech_signal, speaking_mask, speed_minima,
    loop_periods, looped_features, matching_minute, style_fidelity, timing_metrics, TakeMotion,
)
from gesturecast.model.core.png import Canvas, encode_png, panel_grid

FPS = 30.0


def _read_png(data: bytes) -> np.ndarray:
    """A strict reader for the PNGs we write (8-bit RGB, filter 0): checks signature, chunk CRCs and sizes."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, chunks = 8, []
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length:pos + 12 + length])
        assert crc == zlib.crc32(kind + body) & 0xFFFFFFFF, kind
        chunks.append((kind, body))
        pos += 12 + length
    assert [k for k, _ in chunks][0] == b"IHDR" and chunks[-1][0] == b"IEND"
    width, height, depth, colour, _, _, _ = struct.unpack(">IIBBBBB", chunks[0][1])
    assert (depth, colour) == (8, 2)
    raw = zlib.decompress(b"".join(b for k, b in chunks if k == b"IDAT"))
    rows = np.frombuffer(raw, dtype=np.uint8).reshape(height, 1 + width * 3)
    assert (rows[:, 0] == 0).all()
    return rows[:, 1:].reshape(height, width, 3)


def _hands_with_minima(times: np.ndarray, duration: float, period: float = 1.5) -> np.ndarray:
    """Two hands (T, 2, 3) moving along x with speed 40·(1 - cos(2π(t - t0)/period))/2: speed minima at t0 + k·period."""
    t = np.arange(int(duration * FPS)) / FPS
    t0 = times[0]
    speed = 20.0 * (1.0 - np.cos(2.0 * np.pi * (t - t0) / period))
    x = np.cumsum(speed) / FPS
    hands = np.zeros((len(t), 2, 3))
    hands[:, 0, 0] = x
    hands[:, 1, 0] = -x
    return hands


# --- metrics ------------------------------------------------------------------------------------------------

def test_beat_consistency_exact_values():
    onsets = np.array([1.0, 2.0, 3.0])
    assert beat_consistency(onsets, onsets) == pytest.approx(1.0)
    assert beat_consistency(onsets, onsets + 0.3) == pytest.approx(math.exp(-0.5))
    assert beat_consistency(onsets, np.array([])) == 0.0
    assert math.isnan(beat_consistency(np.array([]), onsets))


def test_hand_speed_minima_on_onsets_score_high_and_shifted_by_half_a_second_low():
    onsets = 1.5 + 1.5 * np.arange(7)
    hands = _hands_with_minima(onsets, 12.0)
    minima = speed_minima(np.linalg.norm(np.diff(hands[:, 0], axis=0), axis=-1) * FPS, FPS)
    np.testing.assert_allclose(minima[(minima > 1.0) & (minima < 11.0)], onsets, atol=0.5 / FPS + 1e-9)
    on = hand_beat_consistency(hands, onsets, FPS)
    shifted = hand_beat_consistency(hands, onsets + 0.5, FPS)
    assert on > 0.99
    assert shifted == pytest.approx(math.exp(-0.25 / 0.18), abs=0.03)
    assert shifted < 0.3


def test_pearson_r_identical_negated_and_constant():
    a = np.array([1.0, 3.0, 2.0, 7.0])
    assert pearson_r(a, a) == pytest.approx(1.0)
    assert pearson_r(a, -2.0 * a + 1.0) == pytest.approx(-1.0)
    assert math.isnan(pearson_r(a, np.ones(4)))
    assert math.isnan(pearson_r(a[:2], a[:2]))


def test_jerk_and_acceleration_of_known_polynomials():
    t = np.arange(60) / FPS
    cubic = np.zeros((60, 2, 3))
    cubic[..., 1] = t[:, None] ** 3
    assert derivative_magnitude(cubic, FPS, 3) == pytest.approx(6.0)
    square = np.zeros((60, 1, 3))
    square[:, 0, 2] = 5.0 * t**2
    assert derivative_magnitude(square, FPS, 2) == pytest.approx(10.0)


def test_timing_metrics_of_motion_against_itself():
    onsets = 1.5 + 1.5 * np.arange(6)
    hands = _hands_with_minima(onsets, 11.0)
    body = np.concatenate([np.zeros((len(hands), 1, 3)), hands], axis=1)
    moved = body.copy()
    moved[..., 1:, 0] *= 0.5
    result = timing_metrics([TakeMotion(body, body, onsets), TakeMotion(body, moved, onsets)], [1, 2], FPS)
    assert result["bc_ratio"] == pytest.approx(1.0)
    assert result["bc_ground_truth"] > 0.99
    assert result["hand_speed_mean"]["generated"] == pytest.approx(0.75 * result["hand_speed_mean"]["ground_truth"])
    assert 0.0 < result["hellinger_hand_speed"] < 1.0
    same = timing_metrics([TakeMotion(body, body, onsets)], [1, 2], FPS)
    assert same["hellinger_hand_speed"] == pytest.approx(0.0, abs=1e-7)
    assert same["jerk"]["generated"] == same["jerk"]["ground_truth"]
    assert same["bc_every_minimum"]["generated"] == same["bc_every_minimum"]["ground_truth"] > 0.99


def test_pairwise_spread_and_pca():
    base = np.zeros((10, 4, 3))
    other = base + np.array([3.0, 4.0, 0.0])
    assert pairwise_spread(np.stack([base, other])) == pytest.approx(5.0)
    assert pairwise_spread(np.stack([base, other, base])) == pytest.approx(10.0 / 3.0)
    rng = np.random.default_rng(0)
    line = np.outer(rng.normal(size=20), rng.normal(size=8)) + 1e-6 * rng.normal(size=(20, 8))
    projection, share = pca_2d(line)
    assert projection.shape == (20, 2) and share[0] > 0.999


# --- region, exemplars, real-speech signal ----------------------------------------------------------------------

def test_region_parsing_membership_and_sampling():
    region = parse_region("height>0.7,extent<0.4")
    assert region == [("height", ">", 0.7), ("extent", "<", 0.4)]
    styles = held_out_styles("height>0.7,extent<0.4", 20, seed=1)
    assert all(in_region(s.as_dict(), region) for s in styles)
    assert len({s.rate for s in styles}) == 20
    assert not in_region({**styles[0].as_dict(), "height": 0.5}, region)
    for bad in ("height>>0.7", "size<0.3", "height>1.5", "height>0.7,height<0.2"):
        with pytest.raises(GesturecastError):
            held_out_styles(bad, 1)


def _take(name: str, label: str, style: list[float], group: int = 0) -> EvalTake:
    vector = np.array(style + [0.5] * (len(AXES) - len(style)))
    empty = np.zeros((1, 1))
    return EvalTake(name, label, vector, False, empty, empty, Path(f"{name}.wav"), Path(f"{name}.bvh"), group)


def test_exemplars_are_nearest_other_take_of_the_same_preset_or_any_label():
    takes = [_take("a", "calm", [0.1]), _take("b", "calm", [0.9]), _take("c", "energetic", [0.12]),
             _take("d", "custom", [0.3, 0.3]), _take("e", "custom", [0.3, 0.3]), _take("f", "tired", [0.8], group=1)]
    chosen = choose_exemplars(takes)
    assert chosen[0] == 1  # same preset label wins over the nearer energetic take
    assert chosen[2] == 0  # the only energetic take: nearest of any label
    assert chosen[3] == 4 and chosen[4] == 3  # custom twins with the same style vector
    assert chosen[5] != 5  # alone in its corpus: any other take
    with pytest.raises(GesturecastError):
        choose_exemplars(takes[:1])


def test_style_fidelity_reports_the_ceiling_the_exemplars_allow():
    """Twins a/b and c/d; a model that copies its exemplar's statistic exactly scores r_vs_exemplar 1, and its r
    against the truth equals the ceiling r(truth, exemplar truth)."""
    takes = [_take(n, "custom", [v, v]) for n, v in (("a", 0.1), ("b", 0.1), ("c", 0.9), ("d", 0.9))]
    truth = [{axis: value for axis in AXES} for value in (1.0, 2.0, 5.0, 8.0)]
    exemplars = choose_exemplars(takes)
    assert exemplars == [1, 0, 3, 2]
    copied = [truth[e] for e in exemplars]
    stats = style_fidelity(takes, exemplars, truth, copied)["statistics"]["extent"]
    ceiling = pearson_r([1.0, 2.0, 5.0, 8.0], [2.0, 1.0, 8.0, 5.0])
    assert stats["r_vs_exemplar"] == pytest.approx(1.0)
    assert stats["r_exemplar_truth"] == pytest.approx(ceiling) and stats["r_all"] == pytest.approx(ceiling)
    assert ceiling < 0.95


def test_real_speech_signal_places_clips_between_noise_pauses():
    sr = 1000
    clips = [np.full(500, 0.5), np.full(300, -0.5)]
    clips[0][:100] = 0.01
    signal, spans = real_speech_signal(clips, gap_s=1.0, sr=sr)
    assert len(signal) == 1000 * 3 + 800
    assert spans == [(1.0, 1.5), (2.5, 2.8)]
    np.testing.assert_allclose(signal[1000:1500], clips[0].astype(np.float32))
    assert 0.0 < np.std(signal[:1000]) < 0.05
    mask = speaking_mask(spans, 120, FPS)
    assert mask.sum() == 15 + 9 and mask[30] and not mask[29] and mask[80] and not mask[90]


# --- PNG ---------------------------------------------------------------------------------------------------------

def test_png_round_trip_and_plot_drawing(tmp_path):
    rng = np.random.default_rng(3)
    pixels = rng.integers(0, 256, size=(7, 11, 3), dtype=np.uint8)
    np.testing.assert_array_equal(_read_png(encode_png(pixels)), pixels)
    canvas = Canvas(200, 120)
    panel = panel_grid(canvas, 1, 1, limits=[((0.0, 1.0), (0.0, 1.0))])[0]
    panel.plot(np.array([0.0, 1.0]), np.array([0.0, 1.0]), (0, 0, 255))
    panel.scatter(np.array([0.5]), np.array([0.5]), (255, 0, 0))
    panel.frame("title 1.5", "x", "y")
    canvas.save(tmp_path / "p.png")
    image = _read_png((tmp_path / "p.png").read_bytes())
    assert image.shape == (120, 200, 3)
    cx, cy = (int(round(v)) for v in panel.to_pixels(np.array(0.5), np.array(0.5)))
    assert tuple(image[cy, cx]) == (255, 0, 0)
    assert (image == (0, 0, 255)).all(axis=-1).sum() > 50
    assert (image == 0).all(axis=-1).sum() > 100  # frame and text


# --- end to end ----------------------------------------------------------------------------------------------------

REPORT_KEYS = {"model", "data", "corpus", "region", "style_fidelity", "timing", "diversity", "stability",
               "style_projection", "real_speech", "targets"}
TIMING_KEYS = {"takes", "bc_generated", "bc_ground_truth", "bc_ratio", "bc_ground_truth_mismatched_audio", "bc_every_minimum",
               "hellinger_hand_speed", "hand_speed_mean", "hand_speed_histogram", "acceleration", "jerk"}
STAT_KEYS = {"statistic", "r_all", "r_held_out", "r_outside", "r_vs_exemplar", "r_exemplar_truth", "mean_truth",
             "mean_generated"}


@pytest.fixture(scope="module")
def tiny_split(tmp_path_factory):
    """Six 10 s synth takes (three explicit styles inside the held-out region, each twice), prepared, and a
    3-step model of the default config trained on them."""
    import torch

    from gesturecast.model.nets.config import load_config
    from gesturecast.model.training.prepare import PrepareOptions, prepare_dataset
    from gesturecast.model.synth.corpus import CUSTOM_LABEL, synthesize_corpus
    from gesturecast.model.synth.speech import Espeak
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
    prepare_dataset("folder", root / "corpus", root / "prepared", cfg.data, PrepareOptions(min_hand_speed=2.0, workers=1))
    cfg = with_overrides(cfg, batch=4, window=32, style_min=32, style_max=48, log_every=1, checkpoint_every=3)
    model = train(cfg, root / "prepared", root / "run", max_steps=3)
    speech = root / "speech"
    speech.mkdir()
    shutil.copy(root / "corpus" / "synth_0000.wav", speech / "clip.wav")
    return root, model


def test_evaluate_quick_end_to_end(tiny_split, capsys):
    from gesturecast.stream.cli import main

    root, model = tiny_split
    out = root / "report.json"
    code = main(["evaluate", "--model", str(model), "--data", str(root / "prepared"), "--corpus", str(root / "corpus"),
                 "--quick", "--stability-minutes", "1", "--json", str(out), "--plots", str(root / "plots"),
                 "--real-speech", str(root / "speech")])
    printed = capsys.readouterr().out
    assert code == 0
    assert "style fidelity" in printed and "BC ratio" in printed and "targets met" in printed
    report = json.loads(out.read_text())
    assert set(report) == REPORT_KEYS
    fidelity = report["style_fidelity"]
    assert fidelity["takes"] == 6 and fidelity["held_out_takes"] == 6
    assert set(fidelity["statistics"]) == set(AXES)
    assert all(set(s) == STAT_KEYS for s in fidelity["statistics"].values())
    assert all(p["exemplar_style_distance"] == pytest.approx(0.0, abs=1e-3) for p in fidelity["per_take"])
    assert all(p["exemplar"] != p["name"] for p in fidelity["per_take"])
    assert set(report["timing"]["all"]) == TIMING_KEYS and set(report["timing"]["held_out"]) == TIMING_KEYS
    assert report["diversity"]["variations"] == 3 and report["diversity"]["takes"] == 4
    assert report["stability"]["minutes"] == pytest.approx(1.0) and report["stability"]["finite"] is True
    assert len(report["style_projection"]["points"]) == 6
    assert report["real_speech"]["files"] == ["clip.wav"] and report["real_speech"]["ratio"] > 0
    assert set(report["targets"]) == {"style_r_all", "style_r_held_out", "bc_ratio", "hellinger_hand_speed",
                                      "stability", "real_speech_ratio"}
    for name in ("style_fidelity.png", "style_pca.png", "speed_profile.png", "stability.png"):
        image = _read_png((root / "plots" / name).read_bytes())
        assert image.shape[0] > 100 and (image != 255).any()


def test_evaluate_bad_inputs_are_one_line_errors(tiny_split, capsys):
    from gesturecast.stream.cli import main

    root, model = tiny_split
    assert main(["evaluate", "--model", str(model), "--data", str(root / "prepared")]) == 2
    assert "one --corpus per --data" in capsys.readouterr().err
    assert main(["evaluate", "--model", str(model), "--data", str(root / "prepared"), "--corpus", str(root / "speech"),
                 "--quick"]) == 2
    err = capsys.readouterr().err
    assert "not a `gesturecast synth` corpus" in err and len(err.strip().splitlines()) == 1
    assert main(["evaluate", "--model", str(model), "--data", str(root / "prepared"), "--corpus", str(root / "corpus"),
                 "--region", "size<3"]) == 2
    assert "--region" in capsys.readouterr().err


def test_stability_compares_minutes_that_hear_the_same_audio() -> None:
    assert matching_minute(60, 19) == 57 and matching_minute(60, 20) == 40 and matching_minute(20, 19) == 19
    assert matching_minute(2, 19) is None and matching_minute(60, 0) is None
    takes = [np.arange(1900 * 2, dtype=float).reshape(1900, 2), np.zeros((1000, 2))]  # 1.6 min of "features"
    looped = looped_features(takes, 5 * 1800, 1800)
    assert looped.shape == (9000, 2)
    np.testing.assert_array_equal(looped[1800:3600], looped[:1800])  # cut to one whole minute, then repeated
    np.testing.assert_array_equal(looped_features([np.ones((100, 2))], 250, 1800), np.ones((250, 2)))  # under a minute
    long = [np.arange(20 * 1800, dtype=float).reshape(-1, 1)]  # 20 minutes of speech, a 6-minute run
    assert loop_periods(long, 6 * 1800, 1800) == 3 and loop_periods(takes, 6 * 1800, 1800) == 1
    np.testing.assert_array_equal(looped_features(long, 6 * 1800, 1800)[3 * 1800:], long[0][:3 * 1800])
