"""Breathing under the energy control, on the shipped model's skeleton and rest pose and its poses of a real ARCTIC
sentence: at energy 0 the chest pitches back and the shoulders rise once a breath, every 3.5 to 5 s, by 0.3 to 2
degrees; at energy 1 and above every feature is bit-identical to the scaling alone; between, the breath is scaled by
1 - energy; the same seed breathes the same; joints a skeleton lacks are skipped."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.features.motion_decoding import pose_transforms
from gesturecast.model.features.motion_features import axis_vector
from gesturecast.model.geometry.rotations import quat_identity, quat_inv, quat_mul, sixd_to_quat
from gesturecast.model.geometry.skeleton import Skeleton
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.stream.live.breathing import BREATH_S, INHALE_SHARE, breath_curve
from gesturecast.stream.live.energy import EnergyScaler
from gesturecast.stream.live.streaming_generator import StreamingGenerator
from helpers.data import ARCTIC

FRAMES = 900  # 30 s at 30 fps: six to eight breaths


@pytest.fixture(scope="module")
def model() -> PretrainedModel:
    torch.set_num_threads(1)
    return PretrainedModel.load("default")


@pytest.fixture(scope="module")
def rest(model: PretrainedModel) -> np.ndarray:
    return model.motion_norm.invert(model.initial_pose().astype(np.float64))


@pytest.fixture(scope="module")
def generated(model: PretrainedModel) -> np.ndarray:
    """The raw pose features (frames, D) the model makes for ARCTIC a0007."""
    poses = StreamingGenerator(model, next(iter(model.styles)), root_mode="locked").push(load_audio(ARCTIC[0]))
    return np.stack([pose.features for pose in poses])


def _scaled(scaler: EnergyScaler, generated: np.ndarray, energies: list[float]) -> np.ndarray:
    """Frame k of the generated features (cycled) scaled at energies[k], one frame after another."""
    out = np.stack([generated[k % len(generated)] for k in range(len(energies))])
    for row, energy in zip(out, energies, strict=True):
        scaler.apply(row, energy)
    return out


def _angles(model: PretrainedModel, features: np.ndarray, reference: np.ndarray, joint: str) -> np.ndarray:
    """Degrees between `joint`'s local rotation in each frame of `features` and of `reference` (frames, D)."""
    layout, index = model.layout, model.skeleton.names.index(joint)
    ours, theirs = (sixd_to_quat(layout.joints(x, layout.rotations)[:, index]) for x in (features, reference))
    turn = quat_mul(quat_inv(theirs), ours)  # its angle by atan2, exact near zero where arccos(w) is not
    return np.degrees(2.0 * np.arctan2(np.linalg.norm(turn[:, 1:], axis=-1), np.abs(turn[:, 0])))


def _scaler(model: PretrainedModel, rest: np.ndarray, seed: int = 0, skeleton: Skeleton | None = None) -> EnergyScaler:
    """A scaler that breathes on `skeleton` (default: the model's)."""
    return EnergyScaler(model.layout, rest, skeleton=skeleton or model.skeleton, fps=model.fps, seed=seed)


def _peaks(values: np.ndarray) -> np.ndarray:
    """Indices of the local maxima of a breath curve."""
    return np.flatnonzero((values[1:-1] > values[:-2]) & (values[1:-1] >= values[2:])) + 1


def test_the_breath_curve_fills_on_the_inhale_and_empties_on_the_exhale() -> None:
    phases = np.linspace(0.0, 1.0, 1001)[:-1]
    curve = np.array([breath_curve(phase) for phase in phases])
    assert curve[0] == 0.0 and breath_curve(INHALE_SHARE) == 1.0 and curve.min() >= 0.0 and curve.max() <= 1.0
    assert breath_curve(0.9999) < 1e-6 and np.abs(np.diff(curve)).max() < 0.01  # back to rest, never a jump


def test_energy_zero_breathes_with_the_expected_period_and_amplitude(
    model: PretrainedModel, rest: np.ndarray, generated: np.ndarray
) -> None:
    still = _scaled(_scaler(model, rest, seed=7), generated, [0.0] * FRAMES)
    rests = np.repeat(rest[None], FRAMES, axis=0)
    chest = _angles(model, still, rests, "Chest")
    assert 0.3 <= chest.max() <= 2.0, chest.max()
    peaks = _peaks(chest)
    assert len(peaks) >= 5, peaks
    periods = np.diff(peaks) / model.fps
    assert periods.min() >= BREATH_S[0] - 0.1 and periods.max() <= BREATH_S[1] + 0.1, periods
    assert periods.std() > 0.05  # each breath draws its own length
    assert np.all([chest[a:b].min() < 0.02 for a, b in zip(peaks[:-1], peaks[1:], strict=True)])  # out to rest
    for joint in ("LeftShoulder", "RightShoulder", "UpperChest"):
        np.testing.assert_array_equal(_peaks(_angles(model, still, rests, joint)), peaks)
    for joint in ("Hips", "Neck", "LeftUpperArm", "LeftHand"):
        assert _angles(model, still, rests, joint).max() < 1e-6, joint  # the rest pose, as before
    # the inhale lifts the upper arms and tips the chest back: positions at the first peak against the first frame
    layout, names = model.layout, model.skeleton.names
    ones, zeros = quat_identity((2,)), np.zeros((2, 3))
    positions = pose_transforms(still[[0, peaks[0]]], layout, model.skeleton, ones, zeros)[3]
    up, forward = axis_vector(layout.up_axis), axis_vector(layout.forward_axis)
    for arm in ("LeftUpperArm", "RightUpperArm"):
        assert (positions[1] - positions[0])[names.index(arm)] @ up > 0.05, arm  # cm
    assert (positions[1] - positions[0])[names.index("Head")] @ forward < -0.1


def test_energy_one_and_above_are_bit_identical_to_the_scaling_alone(
    model: PretrainedModel, rest: np.ndarray, generated: np.ndarray
) -> None:
    energies = [1.0] * 60 + [0.0] * 60 + [1.0] * 60 + [1.5] * 60 + [1.0] * 60
    breathing = _scaled(_scaler(model, rest), generated, energies)
    alone = _scaled(EnergyScaler(model.layout, rest), generated, energies)
    source = generated[np.arange(len(energies)) % len(generated)]
    above, exact = np.array(energies) >= 1.0, np.array(energies) == 1.0
    np.testing.assert_array_equal(breathing[above], alone[above])
    np.testing.assert_array_equal(breathing[exact], source[exact])
    assert _angles(model, breathing[60:120], alone[60:120], "Chest").max() > 0.3  # it does breathe at 0


def test_the_breath_is_weighted_by_one_minus_energy(
    model: PretrainedModel, rest: np.ndarray, generated: np.ndarray
) -> None:
    still = _scaled(_scaler(model, rest, seed=3), generated, [0.0] * 200)
    rests = np.repeat(rest[None], 200, axis=0)
    for energy in (0.25, 0.5, 0.9):
        half = _scaled(_scaler(model, rest, seed=3), generated, [energy] * 200)
        alone = _scaled(EnergyScaler(model.layout, rest), generated, [energy] * 200)
        for joint in ("Chest", "LeftShoulder"):
            np.testing.assert_allclose(
                _angles(model, half, alone, joint), (1.0 - energy) * _angles(model, still, rests, joint), atol=1e-4
            )


def test_the_same_seed_breathes_the_same_and_reset_starts_again(
    model: PretrainedModel, rest: np.ndarray, generated: np.ndarray
) -> None:
    scaler = _scaler(model, rest, seed=11)
    first = _scaled(scaler, generated, [0.0] * 400)
    np.testing.assert_array_equal(_scaled(_scaler(model, rest, seed=11), generated, [0.0] * 400), first)
    scaler.reset()
    np.testing.assert_array_equal(_scaled(scaler, generated, [0.0] * 400), first)
    other = _scaled(_scaler(model, rest, seed=12), generated, [0.0] * 400)
    assert np.abs(other - first).max() > 1e-4


def test_joints_a_skeleton_lacks_are_skipped(model: PretrainedModel, rest: np.ndarray, generated: np.ndarray) -> None:
    renamed = {"UpperChest": "Chest2", "LeftShoulder": "LeftClavicle"}
    skeleton = replace(model.skeleton, names=tuple(renamed.get(name, name) for name in model.skeleton.names))
    still = _scaled(_scaler(model, rest, skeleton=skeleton), generated, [0.0] * 150)
    rests = np.repeat(rest[None], 150, axis=0)
    assert _angles(model, still, rests, "UpperChest").max() < 1e-6
    assert _angles(model, still, rests, "LeftShoulder").max() < 1e-6
    assert (
        _angles(model, still, rests, "Chest").max() > 0.3 and _angles(model, still, rests, "RightShoulder").max() > 0.5
    )
    bare = replace(model.skeleton, names=tuple(f"Joint{k}" for k in range(len(model.skeleton.names))))
    alone = _scaled(EnergyScaler(model.layout, rest), generated, [0.0] * 30)
    np.testing.assert_array_equal(_scaled(_scaler(model, rest, skeleton=bare), generated, [0.0] * 30), alone)
