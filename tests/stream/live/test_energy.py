"""The energy control on the shipped model and a real ARCTIC sentence: energy 0 stills the hands within 1 s, 1.5
enlarges their motion, 1 leaves every pose exactly as generated; the ramp is linear over 0.3 s, the scaling is the
rest pose at 0 and the generated pose at 1, and bad values are refused."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.geometry.rotations import quat_inv, quat_mul, sixd_to_quat
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.stream.live.energy import RAMP_S, EnergyRamp, EnergyScaler
from gesturecast.stream.live.streaming_generator import Pose, StreamingGenerator
from helpers.data import ARCTIC

BLOCK = 1600  # 0.1 s of 16 kHz audio, as a live source delivers it
CHANGE_S = 1.0  # when the energy is set
SETTLED_S = CHANGE_S + 1.0  # the acceptance window starts 1 s after the change


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)


@pytest.fixture(scope="module")
def model() -> PretrainedModel:
    return PretrainedModel.load("default")


@pytest.fixture(scope="module")
def speech() -> np.ndarray:
    return load_audio(ARCTIC[0])


def _poses(model: PretrainedModel, speech: np.ndarray, energy: float | None) -> list[Pose]:
    """The poses of `speech` pushed in 0.1 s blocks, the energy set to `energy` at CHANGE_S (None: never set)."""
    generator = StreamingGenerator(model, next(iter(model.styles)), root_mode="locked")
    poses: list[Pose] = []
    for start in range(0, speech.shape[0], BLOCK):
        if energy is not None and start == int(CHANGE_S * 16000):
            generator.set_energy(energy)
        poses += generator.push(speech[start : start + BLOCK])
    return poses


def hand_speeds(model: PretrainedModel, poses: list[Pose]) -> np.ndarray:
    """Mean speed of the two wrists (skeleton units per second) per frame step."""
    hands = [model.skeleton.names.index(name) for name in ("LeftHand", "RightHand")]
    positions = np.stack([pose.world_positions[hands] for pose in poses])
    return np.linalg.norm(np.diff(positions, axis=0), axis=-1).mean(axis=-1) * model.fps


@pytest.fixture(scope="module")
def baseline(model: PretrainedModel, speech: np.ndarray) -> list[Pose]:
    return _poses(model, speech, None)


def test_energy_zero_stills_the_hands_and_one_and_a_half_enlarges_them(
    model: PretrainedModel, speech: np.ndarray, baseline: list[Pose]
) -> None:
    settled = int(SETTLED_S * model.fps)
    reference = hand_speeds(model, baseline)
    assert reference[settled:].mean() > 1.0  # the hands do move at energy 1 (cm/s)
    ratios = {}
    for energy in (0.0, 1.5):
        poses = _poses(model, speech, energy)
        speeds = hand_speeds(model, poses)
        change = int(CHANGE_S * model.fps)
        np.testing.assert_array_equal(speeds[: change - 1], reference[: change - 1])  # nothing before the change
        ratios[energy] = speeds[settled:].mean() / reference[settled:].mean()
    assert ratios[0.0] < 0.2 and ratios[1.5] > 1.3, ratios


def test_energy_one_leaves_every_pose_as_generated(
    model: PretrainedModel, speech: np.ndarray, baseline: list[Pose]
) -> None:
    poses = _poses(model, speech, 1.0)
    for ours, theirs in zip(poses, baseline, strict=True):
        np.testing.assert_array_equal(ours.features, theirs.features)
        np.testing.assert_array_equal(ours.world_positions, theirs.world_positions)


def test_energy_zero_is_the_rest_pose_and_scaling_follows_the_rotation(model: PretrainedModel) -> None:
    layout = model.layout
    rest = model.motion_norm.invert(model.initial_pose().astype(np.float64))
    scaler = EnergyScaler(layout, rest)
    moved = model.motion_norm.invert(np.random.default_rng(0).normal(0.0, 1.0, layout.dim))
    still = moved.copy()
    scaler.apply(still, 0.0)
    rest_q, moved_q = (sixd_to_quat(layout.joints(x, layout.rotations)) for x in (rest, moved))
    np.testing.assert_allclose(np.abs(np.sum(sixd_to_quat(layout.joints(still, layout.rotations)) * rest_q, -1)), 1.0)
    np.testing.assert_array_equal(np.delete(still, np.r_[layout.rotations]), np.delete(moved, np.r_[layout.rotations]))
    half, more = moved.copy(), moved.copy()
    scaler.apply(half, 0.5)
    scaler.apply(more, 1.5)
    angle = {}
    for name, features in (("moved", moved), ("half", half), ("more", more)):
        q = quat_mul(quat_inv(rest_q), sixd_to_quat(layout.joints(features, layout.rotations)))
        angle[name] = 2.0 * np.arccos(np.clip(np.abs(q[:, 0]), 0.0, 1.0))
    small = angle["moved"] < 2.0  # radians: 1.5 times it stays on the short arc
    np.testing.assert_allclose(angle["half"], 0.5 * angle["moved"], atol=1e-6)
    np.testing.assert_allclose(angle["more"][small], 1.5 * angle["moved"][small], atol=1e-6)
    unchanged = moved.copy()
    scaler.apply(unchanged, 1.0)
    np.testing.assert_array_equal(unchanged, moved)


def test_the_ramp_is_linear_over_its_time_and_bounded() -> None:
    ramp = EnergyRamp(30.0)
    ramp.set(0.0)
    frames = int(round(RAMP_S * 30.0))
    values = [ramp.step() for _ in range(frames + 3)]
    np.testing.assert_allclose(values[:frames], 1.0 - np.arange(1, frames + 1) / frames, atol=1e-12)
    assert values[frames:] == [0.0] * 3
    ramp.set(1.5)
    assert ramp.step() == pytest.approx(1.5 / frames) and ramp.target == 1.5
    for bad in (-0.01, 1.51, float("nan"), float("inf")):
        with pytest.raises(GesturecastError, match=r"energy must be a number from 0 to 1.5"):
            ramp.set(bad)
    assert ramp.target == 1.5


def test_the_generator_refuses_bad_energy_and_reset_restores_it(model: PretrainedModel) -> None:
    with pytest.raises(GesturecastError, match="energy must be"):
        StreamingGenerator(model, next(iter(model.styles)), energy=2.0)
    generator = StreamingGenerator(model, next(iter(model.styles)), energy=0.5)
    generator.set_energy(1.25)
    with pytest.raises(GesturecastError, match="energy must be"):
        generator.set_energy(-1.0)
    assert generator.energy == 1.25
    generator.reset()
    assert generator.energy == 0.5


def test_a_stream_at_energy_zero_still_breathes(model: PretrainedModel, speech: np.ndarray) -> None:
    poses = _poses(model, speech, 0.0)
    chest = model.skeleton.names.index("Chest")
    late = [p for p in poses if p.time > CHANGE_S + 2 * RAMP_S]
    rotations = np.stack([p.local_rotations[chest] for p in late])
    angles = np.degrees(2.0 * np.arccos(np.clip(np.abs(np.sum(rotations * rotations[:1], -1)), 0.0, 1.0)))
    assert 0.3 <= angles.max() <= 4.0  # the chest moves with the breath, about a degree, long after the hands stilled
