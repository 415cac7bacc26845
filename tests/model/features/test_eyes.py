"""Blinks and gaze over a simulated 10 minutes of talk: natural intervals, blinks at phrase ends, never two within
0.3 s, a short closing-opening curve, gaze on the camera while speaking and a little away in pauses, seeded; a gaze
target moves the point held, smoothly."""

from __future__ import annotations

import numpy as np
import pytest

from gesturecast.model.features.eyes import EYE_NAMES, FULL_LOOK_DEG, EyeModel, blink_curve

FPS = 30.0
BLINK, UP, DOWN, LEFT, RIGHT = range(len(EYE_NAMES))


def talk(minutes: float, seed: int = 0) -> np.ndarray:
    """Voice activity frame by frame: phrases of 1.5-4 s (syllables: the voice dips between them) and pauses of
    0.3-2.5 s."""
    rng = np.random.default_rng(seed)
    parts, total = [], 0
    while total < minutes * 60 * FPS:
        phrase = int(rng.uniform(1.5, 4.0) * FPS)
        syllables = 0.5 + 0.5 * np.sin(2 * np.pi * 4.0 * np.arange(phrase) / FPS) ** 2
        parts += [syllables, np.zeros(int(rng.uniform(0.3, 2.5) * FPS))]
        total += phrase + len(parts[-1])
    return np.concatenate(parts)


def run(voice: np.ndarray, seed: int = 0) -> np.ndarray:
    eyes = EyeModel(FPS, seed)
    return np.stack([eyes.step(v).copy() for v in voice])


@pytest.fixture(scope="module")
def ten_minutes() -> tuple[np.ndarray, np.ndarray]:
    voice = talk(10.0)
    return voice, run(voice)


def blink_starts(out: np.ndarray) -> np.ndarray:
    blink = out[:, BLINK]
    return np.flatnonzero((blink[1:] > 0) & (blink[:-1] == 0)) + 1


def test_blink_intervals_are_natural(ten_minutes: tuple[np.ndarray, np.ndarray]) -> None:
    _, out = ten_minutes
    intervals = np.diff(blink_starts(out)) / FPS
    assert 2.0 <= np.median(intervals) <= 6.0
    assert intervals.min() >= 0.3
    assert out[:, BLINK].max() == 1.0 and out.min() >= 0.0 and out.max() <= 1.0


def test_blinks_come_more_often_at_phrase_ends(ten_minutes: tuple[np.ndarray, np.ndarray]) -> None:
    voice, out = ten_minutes
    speaking = voice > 0.1
    ends = np.flatnonzero(speaking[:-1] & ~speaking[1:]) + 1
    after = np.zeros(len(voice), bool)
    for end in ends:
        after[end : end + int(FPS)] = True
    starts = blink_starts(out)
    rate_after = np.isin(starts, np.flatnonzero(after)).sum() / after.sum()
    assert rate_after > 1.5 * len(starts) / len(voice)


def test_a_blink_is_a_short_closing_opening_curve() -> None:
    curve = blink_curve(FPS)
    assert 0.15 <= len(curve) / FPS <= 0.25
    top = int(curve.argmax())
    assert curve[top] == 1.0 and curve[-1] == 0.0
    assert np.all(np.diff(curve[: top + 1]) > 0) and np.all(np.diff(curve[top:]) < 0)
    assert top + 1 < len(curve) - top  # closing is faster than opening


def test_gaze_holds_the_camera_while_speaking_and_wanders_in_pauses(ten_minutes: tuple[np.ndarray, np.ndarray]) -> None:
    voice, out = ten_minutes
    look = out[:, [UP, DOWN, LEFT, RIGHT]].max(axis=1)
    speaking = voice > 0.1
    assert np.quantile(look[speaking], 0.9) < 0.15  # micro-saccades: a few degrees
    assert look[~speaking].mean() > 1.5 * look[speaking].mean()  # looking away a little in pauses
    assert np.all(out[:, UP] * out[:, DOWN] == 0) and np.all(out[:, LEFT] * out[:, RIGHT] == 0)


def test_seeded_and_deterministic() -> None:
    voice = talk(1.0, seed=3)
    np.testing.assert_array_equal(run(voice, seed=5), run(voice, seed=5))
    assert not np.array_equal(run(voice, seed=5), run(voice, seed=6))
    eyes = EyeModel(FPS, 5)
    first = np.stack([eyes.step(v).copy() for v in voice])
    out = eyes.out
    eyes.reset()
    np.testing.assert_array_equal(np.stack([eyes.step(v).copy() for v in voice]), first)
    assert eyes.out is out  # the output array is reused, never reallocated


def held(target: tuple[float, float], seconds: float = 3.0, seed: int = 0) -> np.ndarray:
    """The outputs over `seconds` of talk with the gaze target set from the start."""
    eyes = EyeModel(FPS, seed)
    eyes.set_target(*target)
    eyes.reset()
    return np.stack([eyes.step(v).copy() for v in talk(seconds / 60, seed=seed)[: int(seconds * FPS)]])


@pytest.mark.parametrize(
    ("target", "dominant"), [((1.0, 0.0), LEFT), ((-1.0, 0.0), RIGHT), ((0.0, 1.0), UP), ((0.0, -1.0), DOWN)]
)
def test_the_gaze_holds_its_target(target: tuple[float, float], dominant: int) -> None:
    out = held(target)
    means = out[:, [UP, DOWN, LEFT, RIGHT]].mean(axis=0)
    others = np.delete(means, [UP, DOWN, LEFT, RIGHT].index(dominant))
    assert means[[UP, DOWN, LEFT, RIGHT].index(dominant)] > 0.8 and others.max() < 0.15, means


def test_saccades_and_look_aways_go_on_about_the_target() -> None:
    out = held((0.5, 0.0), seconds=60.0)
    yaw = (out[:, LEFT] - out[:, RIGHT]) * FULL_LOOK_DEG
    pitch = (out[:, UP] - out[:, DOWN]) * FULL_LOOK_DEG
    assert abs(np.median(yaw) - 10.0) < 1.5 and abs(np.median(pitch)) < 1.5
    assert yaw.std() > 0.5 and pitch.std() > 0.5  # the eyes keep moving about the point held


def test_a_new_target_is_reached_smoothly() -> None:
    eyes = EyeModel(FPS, 2)
    voice = talk(0.1, seed=2)
    out = [eyes.step(v).copy() for v in voice[:30]]
    eyes.set_target(-1.0, 0.0)
    out += [eyes.step(v).copy() for v in voice[30:60]]
    yaw = (np.stack(out)[:, LEFT] - np.stack(out)[:, RIGHT]) * FULL_LOOK_DEG
    steps = np.abs(np.diff(yaw[29:]))
    assert steps.max() < 0.5 * FULL_LOOK_DEG  # moved in several frames, never one jump
    assert len(np.flatnonzero(steps > 1.0)) >= 3
    assert yaw[30 + int(0.3 * FPS) :].mean() < -0.8 * FULL_LOOK_DEG  # there within 0.3 s
    eyes.set_target(5.0, -5.0)
    assert eyes.target == (1.0, -1.0)  # clipped to the square
