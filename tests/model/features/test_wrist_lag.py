"""The hands' follow-through on the shipped model's skeleton: a still arm leaves the hand as generated, a swinging
arm makes the hand trail by LAG_S times its angular velocity (at most MAX_DEG), a pure twist of the forearm makes
none, and nothing but the two hands' rotations changes."""

from __future__ import annotations

import numpy as np
import pytest

from gesturecast.model.features.motion_decoding import local_rotation_matrices
from gesturecast.model.features.wrist_lag import LAG_S, MAX_DEG, WristLag, arm_chains, rotation_of
from gesturecast.model.geometry.rotations import matrix_to_sixd, sixd_to_matrix
from gesturecast.model.inference.pretrained import PretrainedModel

FPS = 30.0


@pytest.fixture(scope="module")
def model() -> PretrainedModel:
    return PretrainedModel.load("default")


def _slot(model: PretrainedModel, name: str) -> slice:
    start = model.layout.rotations.start + 6 * model.skeleton.names.index(name)
    return slice(start, start + 6)


def _swing(model: PretrainedModel, axis: np.ndarray, rate: float, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Rest features with the left forearm turning at `rate` rad/s about `axis` (in its own frame), before and
    after the follow-through."""
    rest = model.motion_norm.invert(model.initial_pose().astype(np.float64))
    rows = np.repeat(rest[None], frames, axis=0)
    forearm = _slot(model, "LeftLowerArm")
    base = sixd_to_matrix(rest[forearm])
    for t in range(frames):
        rows[t, forearm] = matrix_to_sixd(base @ rotation_of(axis * rate * t / FPS))
    lagged = rows.copy()
    wrists = WristLag(model.layout, model.skeleton, FPS)
    for row in lagged:
        wrists.apply(row)
    return rows, lagged


def _across(model: PretrainedModel) -> np.ndarray:
    """A unit axis across the left forearm (perpendicular to the hand's offset from it)."""
    along = _along(model)
    return np.cross(along, [0.0, 1.0, 0.0]) / np.linalg.norm(np.cross(along, [0.0, 1.0, 0.0]))


def _along(model: PretrainedModel) -> np.ndarray:
    """The unit axis along the left forearm, in its own frame (the hand's offset from it)."""
    offset = model.skeleton.offsets[model.skeleton.names.index("LeftHand")]
    return offset / np.linalg.norm(offset)


def _hand_turn_deg(model: PretrainedModel, before: np.ndarray, after: np.ndarray) -> np.ndarray:
    hand = _slot(model, "LeftHand")
    relative = np.swapaxes(sixd_to_matrix(before[:, hand]), -1, -2) @ sixd_to_matrix(after[:, hand])
    return np.degrees(np.arccos(np.clip((np.trace(relative, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)))


def test_both_arms_are_found(model: PretrainedModel) -> None:
    names = [[model.skeleton.names[j] for j in chain] for chain in arm_chains(model.skeleton)]
    assert names == [
        ["LeftShoulder", "LeftUpperArm", "LeftLowerArm", "LeftHand"],
        ["RightShoulder", "RightUpperArm", "RightLowerArm", "RightHand"],
    ]


def test_a_still_arm_leaves_the_hand_as_generated(model: PretrainedModel) -> None:
    rows, lagged = _swing(model, _across(model), 0.0, 20)
    np.testing.assert_allclose(lagged, rows, atol=1e-12)


def test_a_swing_makes_the_hand_trail_and_only_the_hands_change(model: PretrainedModel) -> None:
    rate = 2.0  # rad/s across the forearm
    rows, lagged = _swing(model, _across(model), rate, 40)
    turn = _hand_turn_deg(model, rows, lagged)
    assert turn[0] == pytest.approx(0.0, abs=1e-9)
    assert turn[-1] == pytest.approx(np.degrees(LAG_S * rate), rel=0.05)  # settled after 40 frames
    hand = _slot(model, "LeftHand")
    lag = sixd_to_matrix(lagged[-1, hand]) @ sixd_to_matrix(rows[-1, hand]).T  # the lag, in the forearm's frame
    axis = np.array([lag[2, 1] - lag[1, 2], lag[0, 2] - lag[2, 0], lag[1, 0] - lag[0, 1]])
    assert np.dot(axis / np.linalg.norm(axis), _across(model)) == pytest.approx(-1.0, abs=1e-6)  # it trails
    hands = np.r_[_slot(model, "LeftHand"), _slot(model, "RightHand")]
    np.testing.assert_array_equal(np.delete(lagged, hands, axis=1), np.delete(rows, hands, axis=1))
    fast_rows, fast = _swing(model, _across(model), 30.0, 40)
    assert _hand_turn_deg(model, fast_rows, fast).max() == pytest.approx(MAX_DEG, abs=0.01)


def test_a_twist_of_the_forearm_makes_no_lag(model: PretrainedModel) -> None:
    rows, lagged = _swing(model, _along(model), 3.0, 30)
    assert _hand_turn_deg(model, rows, lagged).max() < 0.01


def test_several_streams_trail_at_once_as_each_alone(model: PretrainedModel) -> None:
    """`apply_many` of three streams, one of which joins late (its first frame only records its arms), gives each
    row what that stream's `apply` alone gives, bit for bit."""
    rng = np.random.default_rng(6)
    _, swung = _swing(model, _across(model), 3.0, 60)
    together = [WristLag(model.layout, model.skeleton, FPS) for _ in range(3)]
    alone = [WristLag(model.layout, model.skeleton, FPS) for _ in range(3)]
    for t in range(60):
        rows = np.stack([swung[t], swung[t] + rng.normal(0.0, 0.02, swung.shape[1]), swung[max(t - 7, 0)]])
        expected = rows.copy()
        if t == 30:
            together[2].reset()
            alone[2].reset()
        WristLag.apply_many(together, rows)
        for k, wrists in enumerate(alone):
            wrists.apply(expected[k])
        np.testing.assert_array_equal(rows, expected)
    assert together[0].lag_degrees.max() > 1.0


def test_the_live_decode_s_local_matrices_give_the_features_path(model: PretrainedModel) -> None:
    """Given the rows' local rotation matrices (as the live decode does), `apply_many` turns the same features, bit
    for bit, and turns the hands in those matrices as decoding the turned features would, to rounding."""
    _, swung = _swing(model, _across(model), 3.0, 40)
    plain, shared = WristLag(model.layout, model.skeleton, FPS), WristLag(model.layout, model.skeleton, FPS)
    for t in range(40):
        rows, expected = swung[t : t + 1].copy(), swung[t : t + 1].copy()
        local = local_rotation_matrices(rows, model.layout)
        WristLag.apply_many([shared], rows, local)
        WristLag.apply_many([plain], expected)
        np.testing.assert_array_equal(rows, expected)
        np.testing.assert_allclose(local, local_rotation_matrices(expected, model.layout), atol=1e-12)
    assert plain.lag_degrees.max() > 1.0  # the hands really turned
