"""The procedural corpus: humanoid, espeak-ng speech, style axes, prosody-timed motion and the corpus writer."""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import librosa
import numpy as np
import pytest
import soundfile as sf

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.humanlike import energy_pauses, humanlike_statistics
from gesturecast.model.features.transcripts import read_words
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.geometry.humanoid import humanoid_skeleton
from gesturecast.model.geometry.rotations import quat_identity
from gesturecast.model.geometry.skeleton import forward_kinematics
from gesturecast.model.synth.corpus import MANIFEST, STYLES, synthesize_corpus
from gesturecast.model.synth.gesture_plan import LONG_PAUSE
from gesturecast.model.synth.motion import FPS, KINDS, synthesize_motion
from gesturecast.model.synth.speech import (
    LIBRARY_ENV,
    LISTENING_S,
    MISSING_MESSAGE,
    Espeak,
    VoiceParams,
    synthesize_speech,
)
from gesturecast.model.synth.statistics import STATISTICS_FILE, format_table, statistics_by_label, take_statistics
from gesturecast.model.synth.style import AXES, PRESETS, Style, measure_style, preset, sample_style
from helpers.prerequisites import missing

SR = 16000


def _espeak_or_skip() -> None:
    try:
        Espeak()
    except GesturecastError as exc:
        missing(f"espeak-ng is missing or unusable, so the synthesiser cannot run: {exc}")


def _speech_in_child(seed: int, duration: float, **options):
    """synthesize_speech in a fresh process.

    espeak-ng's engine is not reliable after other tests used it in this one (the corpus writer forks a fresh child
    per take for the same reason). An executor, not a Pool: a child that dies (seen once in a run of this file after
    test_stream_cli) leaves Pool.apply waiting forever, while the executor reports it, and the synthesis is tried
    again in another fresh process.
    """
    _espeak_or_skip()
    for attempt in range(3):
        executor = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
        future = executor.submit(
            synthesize_speech, np.random.default_rng(seed), duration, VoiceParams("en-us", 165, 50, 60), **options
        )
        try:
            return future.result(timeout=120)
        except (BrokenProcessPool, TimeoutError):
            if attempt == 2:
                raise
        finally:
            for process in list(executor._processes.values()):  # a hung child must not hang the test run
                process.kill()
            executor.shutdown(wait=False, cancel_futures=True)


@pytest.fixture(scope="module")
def speech():
    """About 12 s of speech with many long pauses."""
    return _speech_in_child(11, 12.0, long_pause_fraction=0.7)


@pytest.fixture(scope="module")
def listening_speech():
    """About 25 s of speech where half the pauses are listening silences."""
    return _speech_in_child(12, 25.0, listening_fraction=0.5)


@pytest.fixture(scope="module")
def minute_speech():
    """About 60 s of speech with the corpus's share of listening silences."""
    return _speech_in_child(13, 60.0, listening_fraction=0.15)


@pytest.fixture(scope="module")
def phrases(speech):
    return [(a, b) for a, b, _ in speech.phrases]


def _db(x: np.ndarray) -> float:
    return float(10.0 * np.log10(np.mean(np.asarray(x, dtype=np.float64) ** 2) + 1e-20))


def _samples(audio: np.ndarray, start: float, end: float) -> np.ndarray:
    return audio[int(round(start * SR)) : int(round(end * SR))]


# --- skeleton -----------------------------------------------------------------------------------------------


def test_humanoid_is_a_tpose_facing_z_with_adult_proportions():
    skeleton = humanoid_skeleton()
    _, world = forward_kinematics(quat_identity((skeleton.num_joints,)), skeleton.offsets, skeleton.parents)
    at = {n: world[skeleton.index(n)] for n in skeleton.names}
    head_top = at["Head"][1] + dict(skeleton.end_sites)[skeleton.index("Head")][1]
    assert 160.0 < head_top < 180.0
    assert at["LeftHand"][0] > 60.0 and at["RightHand"][0] < -60.0
    assert abs(at["LeftHand"][1] - at["LeftUpperArm"][1]) < 1e-9
    assert at["LeftToes"][2] > at["LeftFoot"][2]
    assert skeleton.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
    assert all(c == ("Zrotation", "Xrotation", "Yrotation") for c in skeleton.channels[1:])
    for name in ("Hips", "UpperChest", "Neck", "LeftShoulder", "RightLowerArm", "LeftToes", "RightUpperLeg"):
        skeleton.index(name)


# --- speech -------------------------------------------------------------------------------------------------


def test_words_are_ordered_inside_the_audio_and_voiced(speech):
    words = speech.words
    assert len(words) >= 10
    starts = np.array([w.start for w in words])
    ends = np.array([w.end for w in words])
    assert np.all(np.diff(starts) > 0) and np.all(ends > starts)
    assert np.all(ends[:-1] <= starts[1:] + 1e-6)
    assert starts[0] >= 0.0 and ends[-1] <= speech.duration
    reference = _db(np.concatenate([_samples(speech.audio, w.start, w.end) for w in words]))
    for w in words:
        assert _db(_samples(speech.audio, w.start, w.end)) > reference - 30.0, w
    for a, b, _ in speech.phrases:
        inside = [w for w in words if a - 1e-6 <= w.start and w.end <= b + 1e-6]
        assert inside, (a, b)


def test_long_pauses_exist_and_are_silent(speech):
    long_pauses = [(a, b) for a, b in speech.pauses if b - a > 0.5]
    assert long_pauses
    speech_level = _db(np.concatenate([_samples(speech.audio, a, b) for a, b, _ in speech.phrases]))
    for a, b in long_pauses:
        assert _db(_samples(speech.audio, a, b)) < min(speech_level - 40.0, -60.0)
        assert not any(a < w.start < b for w in speech.words)


def test_listening_silences_are_long_and_the_hands_rest_in_them(listening_speech):
    lengths = np.array([b - a for a, b in listening_speech.pauses])
    listening = [(a, b) for a, b in listening_speech.pauses if b - a >= LISTENING_S[0]]
    assert listening and np.all((lengths <= 1.6) | ((lengths >= LISTENING_S[0]) & (lengths <= LISTENING_S[1])))
    phrases = [(a, b) for a, b, _ in listening_speech.phrases]
    motion = synthesize_motion(listening_speech.audio, SR, phrases, preset("energetic"), np.random.default_rng(2))[0]
    _, world = motion.world()
    names = motion.skeleton.names
    hands = world[:, [names.index("LeftHand"), names.index("RightHand")]] - world[:, names.index("Chest")][:, None]
    speed = np.linalg.norm(np.diff(hands, axis=0), axis=-1).mean(axis=1) * FPS
    times = (np.arange(len(speed)) + 0.5) / FPS
    speaking = np.any([(times >= a) & (times < b) for a, b in phrases], axis=0)
    # after the retraction (at most 0.75 s) and before the next preparation (at most 0.6 s): only breathing and sway
    resting = np.any([(times >= a + 1.0) & (times < b - 0.7) for a, b in listening], axis=0)
    assert speed[resting].mean() < 0.15 * speed[speaking].mean(), (speed[resting].mean(), speed[speaking].mean())


def test_missing_espeak_gives_the_clear_error(tmp_path, monkeypatch):
    with pytest.raises(GesturecastError, match=MISSING_MESSAGE):
        Espeak(str(tmp_path / "no-libespeak-ng.so.1"))
    monkeypatch.setenv(LIBRARY_ENV, str(tmp_path / "missing.so"))
    with pytest.raises(GesturecastError, match="apt-get install espeak-ng"):
        synthesize_corpus(tmp_path / "corpus", 0.1, seed=0, take_seconds=6.0, show_progress=False)
    assert not (tmp_path / "corpus").exists()


# --- style --------------------------------------------------------------------------------------------------


def test_presets_and_sampling_stay_in_range():
    assert {"neutral", "calm", "energetic", "orator", "tired"} <= set(PRESETS)
    rng = np.random.default_rng(0)
    for label in list(PRESETS) + ["random"]:
        vector = sample_style(rng, label).vector()
        assert vector.shape == (len(AXES),) and np.all((0 <= vector) & (vector <= 1))
    assert np.allclose(Style.from_vector(preset("orator").vector()).vector(), preset("orator").vector())
    with pytest.raises(GesturecastError):
        Style(extent=1.5)
    with pytest.raises(GesturecastError):
        preset("sleepy")


@pytest.mark.parametrize("axis", AXES)
def test_each_style_axis_moves_its_statistic(axis, speech, phrases):
    base = Style(**{a: 0.5 for a in AXES})
    measured = []
    for value in (0.05, 0.95):
        style = dataclasses.replace(base, **{axis: value})
        motion = synthesize_motion(speech.audio, SR, phrases, style, np.random.default_rng(3))[0]
        measured.append(measure_style(motion)[axis])
    low, high = measured
    assert high > low + 0.1 * max(abs(low), abs(high), 0.1), (axis, low, high)


# --- motion -------------------------------------------------------------------------------------------------


def test_strokes_land_on_audio_onsets_and_phases_are_ordered(speech, phrases):
    motion, events, _ = synthesize_motion(speech.audio, SR, phrases, preset("energetic"), np.random.default_rng(5))
    assert len(events) >= 5
    onsets = librosa.onset.onset_detect(y=speech.audio, sr=SR, units="time")
    strokes = np.array([e.stroke_end for e in events])
    assert np.mean(np.min(np.abs(strokes[:, None] - onsets[None, :]), axis=1)) < 0.1
    for hand in ("left", "right"):  # each hand's gestures are ordered and never overlap; the two hands may
        previous_end = 0.0
        for e in [e for e in events if e.involves(hand)]:
            assert e.kind in KINDS and e.hands in ("left", "right", "both")
            assert previous_end <= e.prep_start < e.stroke_start < e.stroke_end <= e.hold_end
            assert e.retract_end is None or e.retract_end > e.hold_end
            start, end, target = e.retract.get(hand, (e.hold_end, e.hold_end, "ready"))
            assert e.hold_end <= start <= end and target in ("rest", "ready")
            if target == "rest":  # full retraction only inside a long pause
                assert any(a - 0.2 <= start and end <= b for a, b in speech.pauses if b - a >= LONG_PAUSE), e
            previous_end = end
    assert motion.num_frames == int(round(speech.duration * FPS))


def test_motion_is_smooth_finite_and_keeps_hands_out_of_the_torso(speech, phrases):
    for label in ("energetic", "orator", "tired"):
        motion = synthesize_motion(speech.audio, SR, phrases, preset(label), np.random.default_rng(7))[0]
        assert np.isfinite(motion.rotations).all() and np.isfinite(motion.positions).all()
        q = motion.rotations
        angle = 2.0 * np.arccos(np.clip(np.abs(np.sum(q[1:] * q[:-1], axis=-1)), 0.0, 1.0))
        assert angle.max() * FPS < 20.0, label
        _, world = motion.world()
        skeleton = motion.skeleton
        hips = world[:, skeleton.index("Hips")]
        chest_z = world[:, skeleton.index("UpperChest"), 2]
        for hand in ("LeftHand", "RightHand"):
            p = world[:, skeleton.index(hand)]
            inside = (np.abs(p[:, 0] - hips[:, 0]) < 10.0) & (p[:, 1] > hips[:, 1]) & (p[:, 2] < chest_z + 8.0)
            assert not inside.any(), (label, hand)
        feet = world[:, [skeleton.index("LeftFoot"), skeleton.index("RightFoot")]]
        assert np.abs(feet - feet[:1]).max() < 0.5


def test_same_speech_different_seeds_give_different_motion(speech, phrases):
    a = synthesize_motion(speech.audio, SR, phrases, preset("neutral"), np.random.default_rng(1))[0]
    b = synthesize_motion(speech.audio, SR, phrases, preset("neutral"), np.random.default_rng(2))[0]
    c = synthesize_motion(speech.audio, SR, phrases, preset("neutral"), np.random.default_rng(1))[0]
    assert np.abs(a.rotations - b.rotations).max() > 0.05
    assert np.array_equal(a.rotations, c.rotations)


# --- human-likeness ---------------------------------------------------------------------------------------


def _minute_motion(minute_speech, label: str, seed: int = 0):
    phrases = [(a, b) for a, b, _ in minute_speech.phrases]
    return synthesize_motion(minute_speech.audio, SR, phrases, preset(label), np.random.default_rng(seed))


def test_a_neutral_minute_moves_like_a_person_not_stiffly(minute_speech):
    motion, events, _ = _minute_motion(minute_speech, "neutral")
    pauses = energy_pauses(minute_speech.audio, SR)
    stats = humanlike_statistics(motion, pauses)
    assert stats["lr_height_corr"] < 0.5, stats  # hands not in lockstep
    assert stats["wrist_sideways_std"] > 6.0, stats  # not a planar, narrow space
    assert stats["beyond_shoulder_p95"] > 15.0, stats
    assert stats["wrist_height"] > 20.0 and stats["wrist_speed"] > 25.0, stats
    assert stats["pause_drops"] <= 0.3, stats  # holds carry through short pauses
    assert stats["head_speed"] > 15.0 and stats["trunk_lean_std"] > 1.0, stats
    assert stats["near_copy"] <= 10.0, stats
    hands = [e.hands for e in events]
    assert hands.count("both") < 0.4 * len(hands) and {"left", "right"} <= set(hands)
    assert len({e.kind for e in events}) >= 5
    one = [e for e in events if e.hands != "both"]
    overlapping = [
        (a, b) for a in one for b in one if a.hands != b.hands and a.prep_start < b.stroke_end < a.hold_end + 0.5
    ]
    assert overlapping  # one hand strokes while the other holds


def test_styles_stay_visibly_different(minute_speech):
    pauses = energy_pauses(minute_speech.audio, SR)
    stats, both = {}, {}
    for label in ("calm", "energetic", "orator", "tired"):
        takes = [_minute_motion(minute_speech, label, seed) for seed in range(3)]  # one seed's minute varies a lot
        rows = [humanlike_statistics(motion, pauses) for motion, _, _ in takes]
        stats[label] = {key: np.mean([row[key] for row in rows]) for key in rows[0]}
        both[label] = np.mean([e.hands == "both" for _, events, _ in takes for e in events])
    assert stats["energetic"]["wrist_speed"] > 1.3 * stats["tired"]["wrist_speed"]
    assert stats["energetic"]["wrist_speed"] > stats["calm"]["wrist_speed"]
    assert stats["energetic"]["wrist_sideways_std"] > stats["calm"]["wrist_sideways_std"] + 3.0
    assert stats["orator"]["wrist_height"] > stats["tired"]["wrist_height"] + 8.0
    assert both["orator"] > both["calm"] and both["orator"] > both["tired"]
    assert stats["calm"]["wrist_sideways_std"] > 6.0 and stats["calm"]["head_speed"] > 15.0


def test_statistics_summary_per_style(minute_speech):
    motion, _, _ = _minute_motion(minute_speech, "neutral")
    row = take_statistics(motion, minute_speech.audio, SR)
    summary = statistics_by_label({"neutral": [row, row]})
    assert summary["neutral"]["takes"] == 2 and summary["neutral"]["wrist_speed"] == pytest.approx(row["wrist_speed"])
    table = format_table(summary)
    assert "lr_height_corr" in table and "neutral" in table


# --- corpus -------------------------------------------------------------------------------------------------


def _tree(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_corpus_layout_ground_truth_and_determinism(tmp_path):
    _espeak_or_skip()
    args = dict(take_seconds=6.0, labels=("energetic", "random"), show_progress=False)
    summary = synthesize_corpus(tmp_path / "a", 0.2, seed=4, workers=2, **args)
    again = synthesize_corpus(tmp_path / "b", 0.2, seed=4, workers=1, **args)
    synthesize_corpus(tmp_path / "c", 0.2, seed=5, workers=1, **args)
    first = _tree(tmp_path / "a")
    assert summary.takes == again.takes == 2 and summary.styles == {"energetic": 1, "random": 1}
    assert first == _tree(tmp_path / "b")
    assert first["synth_0000.wav"] != _tree(tmp_path / "c")["synth_0000.wav"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]

    styles = json.loads(first[STYLES])
    manifest = json.loads(first[MANIFEST])
    assert styles == {"synth_0000": "energetic", "synth_0001": "random"}
    assert manifest["axes"] == list(AXES) and set(manifest["takes"]) == set(styles) and manifest["listening"] == 0.15
    for name, take in manifest["takes"].items():
        assert set(take["style"]) == set(AXES) and take["style_label"] == styles[name]
        assert {"voice", "rate", "pitch", "pitch_range", "seed", "phrases", "pauses", "events"} <= set(take)
        assert all(
            set(e) >= {"kind", "prep_start", "stroke_start", "stroke_end", "hold_end", "retract_end"}
            for e in take["events"]
        )
        audio, rate = sf.read(tmp_path / "a" / f"{name}.wav")
        assert rate == SR and audio.ndim == 1 and sf.info(str(tmp_path / "a" / f"{name}.wav")).subtype == "PCM_16"
        motion = read_bvh(tmp_path / "a" / f"{name}.bvh")
        assert motion.fps == FPS and motion.skeleton.names == humanoid_skeleton().names
        assert motion.num_frames == take["frames"] == int(round(len(audio) / SR * FPS))
        words = read_words(tmp_path / "a" / f"{name}.json")
        assert len(words) == take["words"] > 0 and words[-1].end <= len(audio) / SR
    assert "by_style" in json.loads(first[STATISTICS_FILE])
    with pytest.raises(GesturecastError, match="not empty"):
        synthesize_corpus(tmp_path / "a", 0.1, seed=4, **args)


def test_takes_per_style_share_one_style_with_different_speech(tmp_path):
    _espeak_or_skip()
    synthesize_corpus(
        tmp_path / "a",
        0.4,
        seed=4,
        take_seconds=6.0,
        labels=("calm", "random"),
        takes_per_style=2,
        show_progress=False,
        workers=1,
    )
    manifest = json.loads((tmp_path / "a" / MANIFEST).read_text())
    takes = [manifest["takes"][f"synth_{i:04d}"] for i in range(4)]
    assert manifest["takes_per_style"] == 2
    assert [t["style_label"] for t in takes] == ["calm", "calm", "random", "random"]
    assert takes[0]["style"] == takes[1]["style"] and takes[2]["style"] == takes[3]["style"]
    assert takes[0]["style"] != takes[2]["style"]
    assert takes[0]["style"] != preset("calm").as_dict()  # sampled around the preset, as with one take per style
    wavs = [(tmp_path / "a" / f"synth_{i:04d}.wav").read_bytes() for i in range(4)]
    assert wavs[0] != wavs[1] and wavs[2] != wavs[3]
    with pytest.raises(GesturecastError, match="takes per style"):
        synthesize_corpus(tmp_path / "b", 0.1, takes_per_style=0, show_progress=False)
