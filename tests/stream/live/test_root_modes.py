"""Root modes (stream/live/root_modes.py): anchored holds the start heading against a steady turn with a bounded,
smooth pull and keeps tilt and short turns; free turns on; anchored translation is anchor_step's; locked is the
start's root. End to end: the shipped model's heading drift over a minute of speech, anchored against free."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.features.humanlike import body_track, heading_drift
from gesturecast.model.geometry.rotations import quat_apply, quat_from_axis_angle, quat_mul
from gesturecast.model.geometry.skeleton import Motion
from gesturecast.model.inference.pretrained import PretrainedModel, asset_path
from gesturecast.stream.live.batched import BatchedGenerator
from gesturecast.stream.live.root_modes import (
    HEADING_TAU_S,
    MAX_HEADING_STEP_DEG,
    RootMode,
    anchor_step,
    wrap_angle,
    yaw_about,
)
from gesturecast.stream.live.streaming_generator import Pose, StreamingGenerator

FPS, SR = 30.0, 16000
UP = np.array([0.0, 1.0, 0.0])


def _run(mode: str, yaws: np.ndarray, positions: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Sent headings (degrees, unwrapped) and positions of a RootMode fed pure-yaw roots at `yaws` (radians)."""
    positions = np.zeros((len(yaws), 3)) if positions is None else positions
    root = RootMode(mode, FPS, UP, radius=50.0)
    sent = [root.apply(rotation, p) for rotation, p in zip(quat_from_axis_angle(UP, yaws), positions)]
    rotations = np.stack([rotation for rotation, _ in sent])
    headings = np.unwrap(2.0 * np.arctan2(rotations[:, 1:] @ UP, rotations[:, 0]))
    return np.degrees(headings), np.stack([position for _, position in sent])


def _spin(degrees_per_second: float, seconds: float) -> np.ndarray:
    """Free root headings (radians) of a steady turn, one per frame."""
    return np.radians(degrees_per_second * np.arange(int(seconds * FPS)) / FPS)


@pytest.mark.parametrize("rate", [0.15, 2.0, -5.0])  # degrees per second: the drift seen, and faster
def test_anchored_holds_the_start_heading_against_a_steady_turn_and_free_turns_on(rate: float) -> None:
    yaws = _spin(rate, 600.0)
    anchored, _ = _run("anchored", yaws)
    free, _ = _run("free", yaws)
    assert np.abs(anchored).max() <= abs(rate) * HEADING_TAU_S + 1e-6  # the leak's steady lag, never more
    assert free[-1] == pytest.approx(rate * (len(yaws) - 1) / FPS)


def test_the_heading_pull_is_bounded_per_frame_and_smooth() -> None:
    yaws = np.concatenate([_spin(60.0, 3.0), np.full(int(30 * FPS), math.radians(180.0 - 1.0))])  # a half turn
    anchored, _ = _run("anchored", yaws)
    pull = np.diff(np.degrees(np.unwrap(yaws))) - np.diff(anchored)
    assert np.abs(pull).max() <= MAX_HEADING_STEP_DEG + 1e-9
    assert np.abs(np.diff(pull)).max() <= 0.02  # no step in the pull: it eases in and out
    assert abs(wrap_angle(math.radians(anchored[-1]))) < math.radians(2.0)  # back home within 30 s


def test_short_turns_pass_and_the_tilt_is_kept() -> None:
    bump = np.radians(20.0) * np.sin(np.linspace(0.0, np.pi, int(0.6 * FPS)))  # a 20-degree look aside for 0.6 s
    anchored, _ = _run("anchored", np.concatenate([np.zeros(30), bump, np.zeros(30)]))
    assert anchored.max() > 18.0
    root = RootMode("anchored", FPS, UP, radius=50.0)
    tilt = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), 0.3)
    for yaw in _spin(5.0, 20.0):
        sent, _ = root.apply(quat_mul(quat_from_axis_angle(UP, yaw), tilt), np.zeros(3))
    assert float(quat_apply(sent, UP) @ UP) == pytest.approx(math.cos(0.3))  # as tilted as the free root
    assert abs(math.degrees(yaw_about(sent, UP))) <= 5.0 * HEADING_TAU_S


def test_anchored_translation_is_anchor_steps_and_turns_with_the_heading() -> None:
    rng = np.random.default_rng(0)
    path = np.cumsum(rng.normal(0.0, 3.0, (900, 3)), axis=0)
    _, sent = _run("anchored", np.zeros(len(path)), path)
    offset, expected = np.zeros(3), []
    root = RootMode("anchored", FPS, UP, radius=50.0)
    for delta in np.diff(path, axis=0, prepend=np.zeros((1, 3))):
        offset = anchor_step(offset, delta, root.decay, root.radius)
        expected.append(offset)
    np.testing.assert_array_equal(sent, np.stack(expected))  # no turn: exactly the translation anchoring of before
    yaws = _spin(5.0, 30.0)  # walking forward 0.2 units per frame while turning: anchored heads elsewhere
    walk = np.cumsum(0.2 * np.stack([np.sin(yaws), np.zeros_like(yaws), np.cos(yaws)], axis=1), axis=0)
    headings, sent = _run("anchored", yaws, walk)
    assert np.linalg.norm(sent, axis=1).max() < 50.0 and abs(headings[-1] - math.degrees(yaws[-1])) > 100.0
    step = sent[1:] / root.decay - sent[:-1]  # this frame's displacement, before the pull back
    np.testing.assert_allclose(np.degrees(np.arctan2(step[:, 0], step[:, 2])), headings[1:], atol=1e-6)


def test_free_passes_the_root_and_locked_sends_the_start() -> None:
    yaws, path = _spin(10.0, 5.0), np.cumsum(np.ones((150, 3)), axis=0)
    free, moved = _run("free", yaws, path)
    np.testing.assert_allclose(free, np.degrees(yaws), atol=1e-9)
    np.testing.assert_array_equal(moved, path)
    root = RootMode("locked", FPS, UP, radius=50.0)
    for yaw, position in zip(yaws, path):
        rotation, at = root.apply(quat_from_axis_angle(UP, yaw), position)
        np.testing.assert_array_equal(rotation, [1.0, 0.0, 0.0, 0.0])
        np.testing.assert_array_equal(at, np.zeros(3))


def test_reset_returns_to_the_start() -> None:
    root = RootMode("anchored", FPS, UP, radius=50.0)
    for yaw in _spin(30.0, 2.0):
        root.apply(quat_from_axis_angle(UP, yaw), np.ones(3) * yaw)
    root.reset()
    rotation, position = root.apply(quat_from_axis_angle(UP, 0.0), np.zeros(3))
    np.testing.assert_allclose(rotation, [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_array_equal(position, np.zeros(3))


def test_the_shipped_model_keeps_facing_its_start_direction_when_anchored() -> None:
    """A minute of the demo's speech looped through the frame loop's batched generator, one free and one anchored
    stream (the same motion otherwise): the shipped model's hips-based heading stays near its start when anchored,
    and the anchoring is what differs between the two (a pull of at most 0.25 degrees a frame; whether the free
    body turns far in one minute depends on the model, so it is not asserted)."""
    torch.set_num_threads(1)
    model = PretrainedModel.load("default")
    speech = load_audio(asset_path("demo_speech.wav"))
    audio = np.tile(speech, int(np.ceil(60 * SR / speech.shape[0])))[: 60 * SR]
    batch = BatchedGenerator(model)
    for mode in ("free", "anchored"):
        batch.add(mode, StreamingGenerator(model, next(iter(model.styles)), root_mode=mode))
    poses: dict[str, list[Pose]] = {"free": [], "anchored": []}
    for start in range(0, audio.shape[0], 4096):
        chunk = audio[start : start + 4096]
        batch.push_many({"free": chunk, "anchored": chunk})
        while batch.ready():
            for mode, pose in batch.step().items():
                poses[mode].append(pose)
    drift, yaw = {}, {}
    for mode, frames in poses.items():
        rotations, positions = (
            np.stack([p.local_rotations for p in frames]),
            np.stack([p.local_positions for p in frames]),
        )
        motion = Motion(model.skeleton, rotations, positions, model.fps)
        drift[mode] = heading_drift(motion)
        forward = body_track(motion, skip_s=0.0).body_axes[:, 2]
        yaw[mode] = np.degrees(np.unwrap(np.arctan2(forward[:, 0], forward[:, 2])))
    assert len(poses["free"]) == len(poses["anchored"]) >= 60 * FPS
    assert abs(drift["anchored"]) < 2.0
    pull = yaw["free"] - yaw["anchored"]
    assert np.abs(pull).max() > 0.5, "the anchored stream turned exactly as the free one: nothing anchored it"
    assert np.abs(np.diff(pull)).max() < 0.25
