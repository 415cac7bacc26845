"""The human-likeness statistics on motions whose answers are known (still, mirrored, independent, repeating arms,
a turning body, hands dropping in a pause), and on the real ZEGGS take, whose reference values are documented."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.features.humanlike import (
    energy_pauses,
    heading_drift,
    humanlike_statistics,
    speech_pause_ratio,
)
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.geometry.humanoid import humanoid_skeleton
from gesturecast.model.geometry.rotations import quat_from_axis_angle
from gesturecast.model.geometry.skeleton import Motion

FPS = 30.0


def _arms(left: np.ndarray, right: np.ndarray, yaw: np.ndarray | None = None) -> Motion:
    """The humanoid with each upper arm raised by an angle (rad) per frame about the forward axis, optionally the
    whole body turned by `yaw` (rad) per frame."""
    skeleton = humanoid_skeleton()
    frames = len(left)
    rotations = np.zeros((frames, skeleton.num_joints, 4))
    rotations[..., 0] = 1.0
    forward = np.array([0.0, 0.0, 1.0])
    rotations[:, skeleton.index("LeftUpperArm")] = quat_from_axis_angle(forward, left)
    rotations[:, skeleton.index("RightUpperArm")] = quat_from_axis_angle(forward, -right)
    if yaw is not None:
        rotations[:, skeleton.index("Hips")] = quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), yaw)
    positions = np.broadcast_to(skeleton.offsets, (frames, skeleton.num_joints, 3)).copy()
    return Motion(skeleton, rotations, positions, FPS)


def _t(seconds: float) -> np.ndarray:
    return np.arange(int(seconds * FPS)) / FPS


def test_still_arms_do_not_move_and_mirrored_arms_correlate() -> None:
    t = _t(12)
    still = humanlike_statistics(_arms(0 * t - 1.2, 0 * t - 1.2))
    assert still["wrist_speed"] == pytest.approx(0.0, abs=1e-6)
    assert still["wrist_sideways_std"] == pytest.approx(0.0, abs=1e-6)
    wave = 0.6 * np.sin(2 * np.pi * 0.37 * t) - 0.6
    mirrored = humanlike_statistics(_arms(wave, wave))
    assert mirrored["lr_height_corr"] == pytest.approx(1.0, abs=1e-6)
    assert mirrored["wrist_speed"] > 10.0
    rng = np.random.default_rng(0)
    other = np.interp(t, t[::15], rng.uniform(-1.2, 0.2, len(t[::15])))
    independent = humanlike_statistics(_arms(wave, other))
    assert abs(independent["lr_height_corr"]) < 0.6


def test_a_repeated_gesture_is_a_near_copy_and_a_random_one_is_not() -> None:
    t = _t(20)
    repeating = 0.5 * np.sin(2 * np.pi * 0.5 * t) - 0.6
    assert humanlike_statistics(_arms(repeating, repeating))["near_copy"] == pytest.approx(100.0)
    rng = np.random.default_rng(1)
    keys = t[::6]
    wander = np.interp(t, keys, rng.uniform(-1.2, 0.3, len(keys)))
    wander2 = np.interp(t, keys, rng.uniform(-1.2, 0.3, len(keys)))
    assert humanlike_statistics(_arms(wander, wander2))["near_copy"] < 10.0


def test_hands_dropping_in_a_pause_count_and_holding_ones_do_not() -> None:
    t = _t(12)
    up = np.where(t < 3.5, -1.3, 0.2)  # arms down at the sides first (their rest), then up
    dropped = up.copy()
    dropped[(t > 6.0) & (t < 7.0)] = -1.3  # down again in the pause, up again after
    pauses = [(6.0, 7.0), (9.0, 12.0)]  # the second is too long to count
    held = humanlike_statistics(_arms(up, up - 0.3), pauses)
    falls = humanlike_statistics(_arms(dropped, dropped), pauses)
    assert held["pauses_counted"] == falls["pauses_counted"] == 1.0
    assert held["pause_drops"] == 0.0 and falls["pause_drops"] == 1.0
    assert np.isnan(humanlike_statistics(_arms(up, up))["pause_drops"])  # no pauses given


def test_speech_pause_ratio_and_heading_drift() -> None:
    t = _t(12)
    moving = 0.5 * np.sin(2 * np.pi * 0.8 * t) - 0.5
    moving[(t > 5.0) & (t < 8.0)] = -0.5
    assert speech_pause_ratio(_arms(moving, moving), [(5.0, 8.0)]) > 10.0
    with pytest.raises(GesturecastError, match="both speech and pauses"):
        speech_pause_ratio(_arms(moving, moving), [])
    turning = _arms(0 * t - 1.2, 0 * t - 1.2, yaw=np.radians(3.0) * t)  # 3 degrees a second
    assert heading_drift(turning) == pytest.approx(3.0 * (t[-1] - 1.0 + 1 / FPS), rel=0.02)


def test_a_short_take_is_refused() -> None:
    with pytest.raises(GesturecastError, match="need at least"):
        humanlike_statistics(_arms(np.zeros(90), np.zeros(90)))


def test_the_zeggs_take_gives_the_documented_reference(zeggs_dir: Path) -> None:
    motion = read_bvh(zeggs_dir / "067_Speech_2_x_1_0.bvh")
    pauses = energy_pauses(load_audio(zeggs_dir / "067_Speech_2_x_1_0.wav", 16000), 16000)
    stats = humanlike_statistics(motion, pauses)
    expected = {
        "wrist_speed": 49.6,
        "wrist_height": 32.9,
        "above_mid": 81.0,
        "wrist_sideways_std": 11.3,
        "beyond_shoulder_p95": 30.7,
        "lr_height_corr": 0.17,
        "head_speed": 34.0,
        "trunk_lean_std": 2.5,
        "near_copy": 0.0,
    }
    for key, value in expected.items():
        assert stats[key] == pytest.approx(value, abs=0.5 if abs(value) >= 1 else 0.01), key
    assert (round(stats["pause_drops"] * stats["pauses_counted"]), stats["pauses_counted"]) == (1, 18)
