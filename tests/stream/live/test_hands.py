"""Procedural fingers: the hand shapes (a relaxed curl towards the palm, mirrored between the hands; an open palm
when presenting; a deeper curl on fast strokes; a seeded pointing hand on a held stretched arm) and their smoothing,
driven by arm positions posed by hand, and on the shipped model's own arms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gesturecast.model.geometry.rotations import quat_apply, quat_mul
from gesturecast.stream.live.hands import (
    BODY_BONES,
    OPEN,
    REST,
    SMOOTH_S,
    LiveHands,
    hand_joints,
    shape_rotations,
)
from gesturecast.stream.wire.frame import FINGER_BONES

FPS = 30.0
JOINTS = {bone: index for index, bone in enumerate(BODY_BONES)}
SHOULDER_Y, SHOULDER_X = 1.44, 0.16
ALONG = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])  # each hand's fingers in the T-pose (left, right)


def body(
    left_wrist: tuple[float, float, float], right_wrist: tuple[float, float, float] | None = None, bend: float = 0.18
) -> np.ndarray:
    """World positions (metres) of BODY_BONES: hips at 1 m, shoulders at 1.44 m, each elbow halfway to its wrist
    and `bend` lower (the right wrist mirrors the left unless given)."""
    left = np.array(left_wrist)
    right = left * [-1.0, 1.0, 1.0] if right_wrist is None else np.array(right_wrist)
    shoulders = np.array([[SHOULDER_X, SHOULDER_Y, 0.0], [-SHOULDER_X, SHOULDER_Y, 0.0]])
    elbows = 0.5 * (shoulders + [left, right]) + [0.0, -bend, 0.0]
    return np.concatenate([[[0.0, 1.0, 0.0]], shoulders, elbows, [left, right]])


HANGING = (0.2, 0.95, 0.12)  # at the side, below the hip–shoulder midpoint
PRESENTING = (0.25, 1.50, 0.40)  # raised and well in front of the body
STRETCHED = (0.72, 1.45, 0.05)  # the arm straight out to the side


def run(hands: LiveHands, positions: np.ndarray, frames: int) -> np.ndarray:
    """Feed the same pose `frames` times; returns the (frames, 30, 4) finger rotations."""
    out = np.zeros((frames, len(FINGER_BONES), 4))
    for frame in range(frames):
        hands.fill(positions, out[frame])
    return out


def tip_directions(rotations: np.ndarray) -> np.ndarray:
    """(..., 2, 5, 3) direction of each finger's distal bone in its hand's T-pose frame (fingers along ±X)."""
    chain = rotations.reshape(rotations.shape[:-2] + (2, 5, 3, 4))
    whole = quat_mul(quat_mul(chain[..., 0, :], chain[..., 1, :]), chain[..., 2, :])
    return quat_apply(whole, np.broadcast_to(ALONG[:, None], whole.shape[:-1] + (3,)))


def curl_degrees(rotations: np.ndarray) -> np.ndarray:
    """(..., 2, 4) how far each non-thumb finger's tip is turned from straight, in degrees."""
    tips = tip_directions(rotations)[..., 1:, :]
    cosines = np.einsum("...hfc,hc->...hf", tips, ALONG)
    return np.degrees(np.arccos(np.clip(cosines, -1.0, 1.0)))


def test_rest_curl_bends_towards_the_palm_on_both_hands_mirrored() -> None:
    rotations = shape_rotations(np.stack([REST, REST]))
    assert rotations.shape == (30, 4)
    np.testing.assert_allclose(np.linalg.norm(rotations, axis=1), 1.0, atol=1e-12)
    left, right = rotations[:15], rotations[15:]
    np.testing.assert_allclose(right, left * [1.0, 1.0, -1.0, -1.0], atol=1e-12)  # mirrored through X = 0
    tips = tip_directions(rotations)
    assert np.all(tips[:, 1:, 1] < -0.2), tips  # every finger tip turned down, towards the palm (palms face -Y)
    assert np.all(np.sign(left[3:, 3]) == -1) and np.all(np.sign(right[3:, 3]) == 1)  # about -Z left, +Z right
    thumb = quat_apply(rotations[[0, 15]], np.array([[1.0, 0.0, 1.0], [-1.0, 0.0, 1.0]]) / math.sqrt(2.0))
    assert np.all(thumb[:, 1] < 0.0)  # the thumb slightly in, under the palm
    curls = curl_degrees(rotations)
    assert np.all(np.diff(curls, axis=-1) > 0), curls  # more curled from index to little


def test_presenting_opens_the_palm_and_spreads_it() -> None:
    hands = LiveHands(JOINTS, FPS)
    rest = curl_degrees(run(hands, body(HANGING), 30)[-1])
    opened = run(hands, body(PRESENTING), 45)[-1]
    assert np.all(curl_degrees(opened) < rest - 10.0), (curl_degrees(opened), rest)
    np.testing.assert_allclose(hands.weights[:, 0], 1.0)
    assert (
        hands.angles[0, 4, 3] - hands.angles[0, 1, 3] < REST[4, 3] - REST[1, 3] - 10.0
    )  # wider between index and little
    assert hands.pointing == [False, False]


def test_fast_strokes_curl_the_fingers_deeper() -> None:
    hands = LiveHands(JOINTS, FPS)
    rest = curl_degrees(run(hands, body(HANGING), 30)[-1])
    out = np.zeros((30, 4))
    curls = []
    for frame in range(45):  # a beat: the wrists sweep 8 cm a frame (2.4 m/s) up and down
        hands.fill(body((HANGING[0], HANGING[1] + (0.08 if frame % 2 else 0.0), HANGING[2])), out)
        curls.append(curl_degrees(out))
    assert np.all(curls[-1] > rest + 10.0), (curls[-1], rest)


def test_a_held_stretched_arm_points_on_some_seeds_and_deterministically() -> None:
    pointed = {}
    for seed in range(10):
        results = []
        for _ in range(2):
            hands = LiveHands(JOINTS, FPS, seed)
            run(hands, body(HANGING), 10)
            rotations = run(hands, body(STRETCHED, HANGING, bend=0.01), 45)[-1]
            results.append((list(hands.pointing), rotations))
        assert results[0][0] == results[1][0]
        np.testing.assert_array_equal(results[0][1], results[1][1])
        pointed[seed] = results[0][0]
        if pointed[seed][0]:
            curls = curl_degrees(rotations)[0]
            assert curls[0] < 5.0 and np.all(curls[1:] > 100.0), curls  # index out, the others curled in
            thumb = quat_mul(quat_mul(rotations[0], rotations[1]), rotations[2])
            assert quat_apply(thumb, np.array([1.0, 0.0, 1.0]) / math.sqrt(2.0))[1] < -0.3  # the thumb over them
        assert not pointed[seed][1]  # the hanging hand never points
    assert 0 < sum(left for left, _ in pointed.values()) < 10, pointed


def test_fingers_move_smoothly_and_settle() -> None:
    hands = LiveHands(JOINTS, FPS)
    run(hands, body(HANGING), 30)
    before = hands.angles
    angles = []
    out = np.zeros((30, 4))
    for _ in range(30):
        hands.fill(body(PRESENTING), out)
        angles.append(hands.angles)
    steps = np.abs(np.diff(np.concatenate([before[None], angles]), axis=0))
    alpha = 1.0 - math.exp(-1.0 / (FPS * SMOOTH_S))
    assert steps.max() <= alpha * np.abs(OPEN - REST).max() + 1e-9
    assert steps[0].max() < 0.3 * np.abs(OPEN - REST).max()  # no snap on the first frame
    np.testing.assert_allclose(angles[-1][0], OPEN, atol=0.02 * np.abs(OPEN - REST).max())  # settled within 1 s


def test_a_non_finite_pose_keeps_the_fingers_where_they_were() -> None:
    hands = LiveHands(JOINTS, FPS)
    last = run(hands, body(PRESENTING), 10)[-1]
    bad = body(PRESENTING)
    bad[5] = np.nan
    again = run(hands, bad, 1)[0]
    np.testing.assert_array_equal(again, last)
    assert np.isfinite(hands.angles).all()


@pytest.mark.parametrize("missing", ["LeftHand", "Hips"])
def test_a_map_without_the_arms_is_refused(missing: str) -> None:
    class Map:
        bone_names = tuple(bone for bone in BODY_BONES if bone != missing)
        chains = tuple((k,) for k in range(len(bone_names)))

    with pytest.raises(ValueError, match=missing):
        hand_joints(Map())
