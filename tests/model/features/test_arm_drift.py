"""The drift of the arms on the shipped model's skeleton: only the upper arms' and forearms' rotations turn, by about
their RMS angles while speaking and by the silent share of them in silence, smoothly (no 30 Hz jitter); a seed and
its reset give the same drift, another seed another one; at energy 0 nothing turns."""

from __future__ import annotations

import numpy as np
import pytest

from gesturecast.model.features.arm_drift import FOREARM_DEG, SILENT_SHARE, UPPER_DEG, ArmDrift
from gesturecast.model.features.wrist_lag import arm_chains
from gesturecast.model.geometry.rotations import sixd_to_matrix
from gesturecast.model.inference.pretrained import PretrainedModel

FPS = 30.0
SPEECH, QUIET = -20.0, -80.0


@pytest.fixture(scope="module")
def model() -> PretrainedModel:
    return PretrainedModel.load("default")


def _rest_rows(model: PretrainedModel, frames: int) -> np.ndarray:
    return np.repeat(model.motion_norm.invert(model.initial_pose().astype(np.float64))[None], frames, axis=0)


def _run(model: PretrainedModel, rows: np.ndarray, levels: list[float], seed: int) -> np.ndarray:
    drift, out = ArmDrift(model.layout, model.skeleton, FPS, seed), rows.copy()
    for row, level in zip(out, levels):
        drift.apply(row, level)
    return out


def _angles_deg(model: PretrainedModel, before: np.ndarray, after: np.ndarray, joint: int) -> np.ndarray:
    """Angle (T,) between a joint's rotation before and after, in degrees."""
    cols = slice(model.layout.rotations.start + 6 * joint, model.layout.rotations.start + 6 * joint + 6)
    a, b = sixd_to_matrix(before[:, cols]), sixd_to_matrix(after[:, cols])
    cos = (np.einsum("tij,tij->t", a, b) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def test_only_the_upper_arms_and_forearms_turn_by_their_angles(model: PretrainedModel) -> None:
    frames = 3000
    rows = _rest_rows(model, frames)
    out = _run(model, rows, [SPEECH] * frames, seed=0)
    chains = arm_chains(model.skeleton)
    assert len(chains) == 2
    turned = np.flatnonzero(np.any(out != rows, axis=0))
    expected = sorted(
        model.layout.rotations.start + 6 * j + k for _, u, f, _ in chains for j in (u, f) for k in range(6)
    )
    assert turned.tolist() == expected
    for _, upper, forearm, _ in chains:
        for joint, rms_deg in ((upper, UPPER_DEG), (forearm, FOREARM_DEG)):
            angle = _angles_deg(model, rows, out, joint)[300:]
            # three axes of rms_deg each: the angle's RMS is sqrt(3) times one axis's
            assert np.sqrt(np.mean(angle**2)) == pytest.approx(np.sqrt(3.0) * rms_deg, rel=0.3)
            cols = out[300:, model.layout.rotations.start + 6 * joint : model.layout.rotations.start + 6 * joint + 6]
            step, bend = np.diff(cols, axis=0), np.diff(cols, 2, axis=0)
            assert np.sqrt(np.mean(bend**2)) < 0.4 * np.sqrt(np.mean(step**2))  # smooth: white noise reads 1.7


def test_energy_zero_leaves_the_arms_as_they_are(model: PretrainedModel) -> None:
    rows = _rest_rows(model, 100)
    drift, out = ArmDrift(model.layout, model.skeleton, FPS, 0), rows.copy()
    for row in out:
        drift.apply(row, SPEECH, scale=0.0)
    np.testing.assert_array_equal(out, rows)


def test_silence_calms_the_drift_to_its_share(model: PretrainedModel) -> None:
    frames = 3000
    rows = _rest_rows(model, frames)
    upper = arm_chains(model.skeleton)[0][1]
    loud = _angles_deg(model, rows, _run(model, rows, [SPEECH] * frames, seed=3), upper)[300:]
    quiet = _angles_deg(model, rows, _run(model, rows, [QUIET] * frames, seed=3), upper)[300:]
    assert np.sqrt(np.mean(quiet**2)) == pytest.approx(SILENT_SHARE * np.sqrt(np.mean(loud**2)), rel=0.05)


def test_a_seed_and_its_reset_repeat_the_drift_and_another_seed_differs(model: PretrainedModel) -> None:
    rows = _rest_rows(model, 200)
    levels = [SPEECH] * 100 + [QUIET] * 100
    first = _run(model, rows, levels, seed=7)
    np.testing.assert_array_equal(first, _run(model, rows, levels, seed=7))
    assert not np.allclose(first, _run(model, rows, levels, seed=8))
    drift, again = ArmDrift(model.layout, model.skeleton, FPS, 7), rows.copy()
    for row, level in zip(rows.copy()[:50], levels):
        drift.apply(row, level)
    drift.reset()
    for row, level in zip(again, levels):
        drift.apply(row, level)
    np.testing.assert_array_equal(again, first)


def test_several_streams_drift_at_once_as_each_alone(model: PretrainedModel) -> None:
    """`apply_many` of three streams (their own seeds, levels and energies, one of them 0) turns each row as that
    stream's `apply` alone does, bit for bit, frame after frame."""
    rng = np.random.default_rng(5)
    frames = 120
    base = _rest_rows(model, frames) + rng.normal(0.0, 0.05, (frames, model.layout.dim))
    levels = rng.choice([SPEECH, QUIET], (frames, 3))
    scales = [1.0, 0.5, 0.0]
    together = [ArmDrift(model.layout, model.skeleton, FPS, seed) for seed in (1, 2, 3)]
    alone = [ArmDrift(model.layout, model.skeleton, FPS, seed) for seed in (1, 2, 3)]
    for t in range(frames):
        rows = np.repeat(base[t][None], 3, axis=0)
        ArmDrift.apply_many(together, rows, levels[t].tolist(), scales)
        for k, drift in enumerate(alone):
            row = base[t].copy()
            drift.apply(row, float(levels[t, k]), scales[k])
            np.testing.assert_array_equal(rows[k], row)
    np.testing.assert_array_equal(rows[2], base[-1])  # energy 0 turns nothing
    assert not np.array_equal(rows[0], rows[1])
