"""The listening state on the shipped model and a real ARCTIC sentence, 8 s of digital silence, then the sentence
again: entered 5.0 to 5.1 s into the silence, the head nods relative to the chest (faster than the model's own
silence, by a pitch of a few degrees), the hips sway, the state is left on the first speech frame with the weight at 0
within 0.3 s and no snap, speech is bit-identical to a stream without listening, and it is deterministic for a seed,
across block sizes and after `reset`. Plus the tracker, the blend and the motion on synthetic inputs, and
`--no-listening`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import torch

from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.features.motion_features import FeatureLayout
from gesturecast.model.features.silence import MAX_FLOOR_DBFS, NOISE_MARGIN_DB, SPEECH_DBFS, SilenceTracker
from gesturecast.model.geometry.rotations import quat_from_matrix, quat_inv, quat_mul, sixd_to_quat
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.stream.cli import main
from gesturecast.stream.live.listening import (
    ENTER_S,
    FADE_IN_S,
    FADE_OUT_S,
    NOD_DEG,
    SWAY_DEG,
    ListeningBlend,
    ListeningLayer,
)
from gesturecast.stream.live.session import SessionOptions, build_engine
from gesturecast.stream.live.streaming_generator import Pose, StreamingGenerator
from helpers.data import ARCTIC, SR

SILENCE_S = 8.0
HOP = 200  # under the smallest gap between two pose frames' last samples: at most one frame per push
EXIT_FRAMES = 9  # 0.3 s at 30 fps


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)


@pytest.fixture(scope="module")
def model() -> PretrainedModel:
    return PretrainedModel.load("default")


@dataclass
class Run:
    """The poses of one stream and its listening state and weight at each frame."""

    poses: list[Pose]
    listening: np.ndarray
    weights: np.ndarray


@pytest.fixture(scope="module")
def audio() -> tuple[np.ndarray, float, float]:
    """Speech, SILENCE_S of digital silence, the speech again; with the silence's start and end (s)."""
    speech = load_audio(ARCTIC[0])
    start = speech.shape[0] / SR
    return np.concatenate([speech, np.zeros(int(SILENCE_S * SR), speech.dtype), speech]), start, start + SILENCE_S


def _run(generator: StreamingGenerator, samples: np.ndarray, block: int = HOP) -> Run:
    poses, listening, weights = [], [], []
    for start in range(0, samples.shape[0], block):
        for pose in generator.push(samples[start : start + block]):
            poses.append(pose)
            listening.append(generator.listening)
            weights.append(generator.listening_weight)
    return Run(poses, np.array(listening), np.array(weights))


def _generator(model: PretrainedModel, listening: bool = True, seed: int = 0) -> StreamingGenerator:
    return StreamingGenerator(model, next(iter(model.styles)), seed=seed, root_mode="locked", listening=listening)


@pytest.fixture(scope="module")
def on(model: PretrainedModel, audio: tuple[np.ndarray, float, float]) -> Run:
    return _run(_generator(model), audio[0])


@pytest.fixture(scope="module")
def off(model: PretrainedModel, audio: tuple[np.ndarray, float, float]) -> Run:
    return _run(_generator(model, listening=False), audio[0])


def _relative(model: PretrainedModel, poses: list[Pose], joint: str, parent: str) -> np.ndarray:
    """(K, 4) world rotation of `joint` relative to `parent`'s, per frame."""
    a, b = (model.skeleton.names.index(name) for name in (joint, parent))
    return quat_from_matrix(np.stack([pose.world_matrices[b].T @ pose.world_matrices[a] for pose in poses]))


def _angles(q: np.ndarray) -> np.ndarray:
    """Rotation angles (degrees) of quaternions (..., 4)."""
    return np.degrees(2.0 * np.arccos(np.clip(np.abs(q[..., 0]), 0.0, 1.0)))


def _speeds(q: np.ndarray, fps: float) -> np.ndarray:
    """Angular speed (degrees per second) of a rotation track (K, 4), per frame step."""
    return _angles(quat_mul(quat_inv(q[:-1]), q[1:])) * fps


def _moments(run: Run, audio: tuple[np.ndarray, float, float]) -> tuple[int, int]:
    """The frame listening is entered and the first speech frame after the silence."""
    end = audio[2]
    back = next(k for k, p in enumerate(run.poses) if p.time >= end and p.audio_level > SPEECH_DBFS)
    return int(np.argmax(run.listening)), back


def test_listening_is_entered_after_five_seconds_of_silence_and_left_on_speech(
    on: Run, audio: tuple[np.ndarray, float, float]
) -> None:
    _, start, end = audio
    entered, back = _moments(on, audio)
    times = np.array([pose.time for pose in on.poses])
    assert on.listening.any() and not on.listening[times < start + 5.0].any()
    assert 5.0 <= times[entered] - start <= 5.1, times[entered] - start
    assert all(pose.audio_level <= SPEECH_DBFS for pose in on.poses[entered:back])  # a silence, by the tracker's rule
    assert on.listening[entered:back].all()
    assert not on.listening[back:].any()  # left on the first speech frame, not re-entered in the 4 s of speech
    assert on.weights[back + EXIT_FRAMES - 1] == 0.0 and (on.weights[back + EXIT_FRAMES - 1 :] == 0.0).all()
    assert np.abs(np.diff(on.weights)).max() < 0.25  # ramps, never a jump
    assert on.weights[entered - 1] == 0.0 and on.weights[entered + round(FADE_IN_S * 30)] == 1.0


def test_the_head_nods_and_the_hips_sway_while_listening(
    model: PretrainedModel, on: Run, off: Run, audio: tuple[np.ndarray, float, float]
) -> None:
    entered, back = _moments(on, audio)
    window = slice(entered, back)
    head_on, head_off = (_relative(model, run.poses, "Head", "Chest") for run in (on, off))
    speed_on, speed_off = (_speeds(q, model.fps)[window].mean() for q in (head_on, head_off))
    assert speed_on > 2.0 and speed_on > speed_off + 0.3, (speed_on, speed_off)
    nod = _angles(quat_mul(quat_inv(head_off), head_on))  # the layer's own head motion
    assert NOD_DEG[0] * 0.9 < nod[window].max() < NOD_DEG[1] * 1.05, nod[window].max()
    assert np.abs(np.diff(nod)).max() < 1.5  # degrees a frame: no snap in, during or out
    hips = model.skeleton.names.index("Hips")
    hips_on, hips_off = (np.stack([pose.local_rotations[hips] for pose in run.poses]) for run in (on, off))
    sway = _angles(quat_mul(quat_inv(hips_off), hips_on))
    assert SWAY_DEG[0] * 0.8 < sway[window].max() < SWAY_DEG[1] * 1.05, sway[window].max()


def test_speech_is_bit_identical_to_a_stream_without_listening(
    on: Run, off: Run, audio: tuple[np.ndarray, float, float]
) -> None:
    entered, back = _moments(on, audio)
    settled = back + EXIT_FRAMES
    assert on.weights[:entered].max() == 0.0 and off.weights.max() == 0.0 and not off.listening.any()
    assert len(on.poses) == len(off.poses)
    for ours, theirs in zip(on.poses[:entered] + on.poses[settled:], off.poses[:entered] + off.poses[settled:]):
        np.testing.assert_array_equal(ours.features, theirs.features)
        np.testing.assert_array_equal(ours.local_rotations, theirs.local_rotations)
        np.testing.assert_array_equal(ours.world_positions, theirs.world_positions)
    assert any(not np.array_equal(a.features, b.features) for a, b in zip(on.poses[entered:back], off.poses))


def test_deterministic_for_a_seed_any_block_size_and_after_reset(
    model: PretrainedModel, on: Run, audio: tuple[np.ndarray, float, float]
) -> None:
    generator = _generator(model)
    _run(generator, audio[0][: SR * 3])
    generator.reset()
    again = _run(generator, audio[0], block=1600)
    for ours, theirs in zip(again.poses, on.poses, strict=True):
        np.testing.assert_array_equal(ours.world_positions, theirs.world_positions)
    entered, back = _moments(on, audio)
    other = _run(_generator(model, seed=1), audio[0])
    np.testing.assert_array_equal(other.listening, on.listening)
    assert not all(np.array_equal(a.features, b.features) for a, b in zip(other.poses[entered:back], on.poses))


def test_the_tracker_on_synthetic_levels() -> None:
    tracker, blend = SilenceTracker(30.0, ENTER_S), ListeningBlend(30.0)
    speech, quiet = -20.0, -90.0  # after quiet frames the gate is SPEECH_DBFS: at it is silence, just over is speech
    levels = [speech] * 10 + [quiet] * 149 + [SPEECH_DBFS] + [SPEECH_DBFS + 0.01] + [quiet] * 200 + [speech] * 12
    states = np.array([tracker.step(level) for level in levels])
    assert not states[:161].any()  # 150 silent frames are 4.97 s: not yet
    assert not states[161:311].any() and states[311:361].all()  # the 151st silent frame is 5.0 s after the first
    assert not states[361:].any() and tracker.silent_frames == 0
    weights = np.array([blend.step(bool(state)) for state in states])
    fade_in, fade_out = round(FADE_IN_S * 30), round(FADE_OUT_S * 30)
    assert (weights[:311] == 0.0).all() and (np.diff(weights[311 : 311 + fade_in]) > 0).all()
    assert weights[311 + fade_in - 1] == 1.0 and (weights[311 + fade_in - 1 : 361] == 1.0).all()
    assert (np.diff(weights[360 : 361 + fade_out]) < 0).all() and weights[361 + fade_out - 1] == 0.0
    assert fade_out <= EXIT_FRAMES
    for _ in range(400):
        tracker.step(quiet)
    assert tracker.entered and tracker.silent_frames == 151  # bounded over a long silence
    tracker.reset()
    assert not tracker.entered and tracker.silent_frames == 0


def test_a_rooms_tone_louder_than_the_fixed_gate_counts_as_silence_and_speech_over_it_does_not() -> None:
    rng = np.random.default_rng(3)
    tracker = SilenceTracker(30.0, ENTER_S)
    room = -48.0 + rng.uniform(-2.0, 2.0, 240)  # a microphone's room tone, above SPEECH_DBFS
    assert room.min() > SPEECH_DBFS
    states = np.array([tracker.step(level) for level in room])
    assert not states[:150].any() and states[200:].all()  # listening within 6.7 s of room tone
    assert tracker.gate == pytest.approx(tracker.floor + NOISE_MARGIN_DB) and tracker.floor < -45.0
    assert not tracker.step(-25.0)  # a spoken frame over the room's tone ends it at once
    talk = SilenceTracker(30.0, ENTER_S)
    words = np.where(np.arange(600) % 12 < 9, -25.0, -45.0) + rng.uniform(-6.0, 6.0, 600)  # 20 s, pauses at -45
    assert not any(talk.step(level) for level in words) and talk.floor <= MAX_FLOOR_DBFS


def test_the_motion_moves_only_the_joints_present_and_nothing_at_weight_zero() -> None:
    names = ("Hips", "Spine", "Head", "LeftHand")  # no Neck: skipped
    layout = FeatureLayout(num_joints=len(names), root_joint="Hips")
    layer = ListeningLayer(layout, names, 30.0, seed=3)
    features = np.random.default_rng(0).normal(size=layout.dim)
    untouched = features.copy()
    layer.step(-120.0)
    layer.apply(features)
    np.testing.assert_array_equal(features, untouched)  # weight 0: not even a round trip through matrices
    for _ in range(400):
        layer.step(-120.0)
    assert layer.listening and layer.weight == 1.0
    moved = [features.copy() for _ in range(150)]
    for frame in moved:
        layer.apply(frame)
    before = sixd_to_quat(layout.joints(untouched, layout.rotations))
    after = np.stack([sixd_to_quat(layout.joints(frame, layout.rotations)) for frame in moved])
    change = _angles(quat_mul(quat_inv(before), after)).max(axis=0)
    assert (change[:3] > 0.1).all() and change[3] < 1e-6, change
    np.testing.assert_array_equal(
        np.delete(moved[0], np.r_[layout.rotations]), np.delete(untouched, np.r_[layout.rotations])
    )
    layer.reset()
    assert not layer.listening and layer.weight == 0.0


def test_no_listening_reaches_the_generator() -> None:
    wav = str(ARCTIC[0])
    assert main(["stream", "--wav", wav, "--fast", "--duration", "0.2", "--no-listening"]) == 0
    for listening in (True, False):
        engine, _ = build_engine(SessionOptions(wav=wav, fast=True, listening=listening, static_dir=None), None)
        engine.close()
        engine.generator.push(np.zeros(6 * SR, np.float32))  # 6 s of silence
        assert engine.generator.listening is listening
