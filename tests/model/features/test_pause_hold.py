"""The hold in pauses on the shipped model's skeleton: speech leaves every feature as generated; a short silence
holds the arms where they were while the model's arms drop, and leaves trunk and head alone; speech brings the
arms back to the model's within the release; a long silence lets go; the same levels give the same output."""

from __future__ import annotations

import numpy as np
import pytest

from gesturecast.model.features.pause_hold import HOLD_S, LET_GO_S, RELEASE_S, PauseHold
from gesturecast.model.features.wrist_lag import arm_chains
from gesturecast.model.inference.pretrained import PretrainedModel

FPS = 30.0
SPEECH, QUIET = -20.0, -80.0


@pytest.fixture(scope="module")
def model() -> PretrainedModel:
    return PretrainedModel.load("default")


def _arm_columns(model: PretrainedModel) -> np.ndarray:
    joints = sorted({j for chain in arm_chains(model.skeleton) for j in chain})
    return np.array([model.layout.rotations.start + 6 * j + k for j in joints for k in range(6)])


def _run(model: PretrainedModel, rows: np.ndarray, levels: list[float]) -> tuple[np.ndarray, list[float]]:
    """`rows` after the hold, and the hold weight of each frame."""
    hold, out, weights = PauseHold(model.layout, model.skeleton, FPS), rows.copy(), []
    for row, level in zip(out, levels):
        hold.apply(row, level)
        weights.append(hold.weight)
    return out, weights


def _two_poses(model: PretrainedModel, frames: int, switch: int) -> np.ndarray:
    """Frames of the rest pose whose arm and spine rotations jump to other values at `switch` (the model dropping
    its hands the moment the speech stops)."""
    rest = model.motion_norm.invert(model.initial_pose().astype(np.float64))
    rows = np.repeat(rest[None], frames, axis=0)
    rows[switch:, _arm_columns(model)] += 0.3
    rows[switch:, model.layout.rotations.start : model.layout.rotations.start + 6] += 0.2  # the first joint's
    return rows


def test_speech_leaves_every_feature_as_generated(model: PretrainedModel) -> None:
    rows = _two_poses(model, 90, 30)
    out, weights = _run(model, rows, [SPEECH] * 90)
    np.testing.assert_array_equal(out, rows)
    assert max(weights) == 0.0


def test_a_short_pause_holds_the_arms_and_speech_brings_them_back(model: PretrainedModel) -> None:
    arms = _arm_columns(model)
    speech_frames, pause_frames = 30, round(1.5 * FPS)
    levels = [SPEECH] * speech_frames + [QUIET] * pause_frames + [SPEECH] * 60
    switch = speech_frames + 6  # the model drops its arms 0.2 s into the pause
    rows = _two_poses(model, len(levels), switch)
    out, weights = _run(model, rows, levels)
    assert max(weights) == 1.0 and weights[speech_frames - 1] == 0.0
    gap = np.abs(rows[speech_frames - 1, arms] - rows[switch, arms]).max()
    held = np.abs(out[speech_frames + pause_frames - 1, arms] - rows[speech_frames - 1, arms]).max()
    assert held < 0.6 * gap  # at the end of the pause the arms are nearer where they were than where they went
    others = np.setdiff1d(np.arange(rows.shape[1]), arms)
    np.testing.assert_array_equal(out[:, others], rows[:, others])  # trunk, head and root untouched
    back = speech_frames + pause_frames + round(RELEASE_S * FPS)
    assert weights[back] == 0.0
    np.testing.assert_array_equal(out[back:], rows[back:])  # after the release: the model's own motion
    steps = np.abs(np.diff(out[:, arms], axis=0)).max(axis=1)
    assert steps.max() < 0.5 * 0.3  # no frame moves an arm by more than half the jump: nothing snaps


def test_a_long_silence_lets_the_arms_go(model: PretrainedModel) -> None:
    levels = [SPEECH] * 30 + [QUIET] * round((HOLD_S + LET_GO_S + 1.0) * FPS)
    rows = _two_poses(model, len(levels), 36)
    out, weights = _run(model, rows, levels)
    assert max(weights) == 1.0 and weights[-1] == 0.0
    np.testing.assert_array_equal(out[-5:], rows[-5:])


def test_the_same_levels_give_the_same_output_after_a_reset(model: PretrainedModel) -> None:
    levels = [SPEECH] * 20 + [QUIET] * 40 + [SPEECH] * 20
    rows = _two_poses(model, len(levels), 25)
    hold, first, again = PauseHold(model.layout, model.skeleton, FPS), rows.copy(), rows.copy()
    for row, level in zip(first, levels):
        hold.apply(row, level)
    hold.reset()
    for row, level in zip(again, levels):
        hold.apply(row, level)
    np.testing.assert_array_equal(first, again)
    assert np.abs(first - rows).max() > 0.05
