"""The measured hand share: numpy equals torch, it reads which arm turns per segment, and a skeleton without arms is a
clear error."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.hand_share import (
    HAND_GAIN,
    hand_feature_dims,
    hand_reading,
    segment_hand_share,
)
from gesturecast.model.features.motion_features import FeatureLayout, Normalizer

NAMES = ("Hips", "Chest", "LeftUpperArm", "LeftLowerArm", "LeftHand", "RightUpperArm", "RightLowerArm", "RightHand")
LAYOUT = FeatureLayout(len(NAMES), root_joint="Chest")
SEGMENT = 30


def _turning(frames: int, left: float, right: float, rng: np.random.Generator) -> np.ndarray:
    """Raw features (frames, D) whose left and right arm joints turn at these speeds (rad/s), in random directions;
    every other dimension random."""
    raw = rng.standard_normal((frames, LAYOUT.dim))
    spin = raw[:, LAYOUT.angular_velocities].reshape(frames, len(NAMES), 3)
    for name, speed in (("LeftUpperArm", left), ("LeftLowerArm", left), ("RightUpperArm", right)):
        axis = spin[:, NAMES.index(name)]
        spin[:, NAMES.index(name)] = speed * axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    spin[:, NAMES.index("RightLowerArm")] = 0.0 if right == 0 else spin[:, NAMES.index("RightUpperArm")]
    raw[:, LAYOUT.angular_velocities] = spin.reshape(frames, -1)
    return raw


@pytest.mark.parametrize("frames", [1, 29, 30, 31, 95])
def test_numpy_and_torch_agree(frames: int) -> None:
    rng = np.random.default_rng(frames)
    x = rng.standard_normal((3, frames, LAYOUT.dim))
    dims = hand_feature_dims(NAMES, LAYOUT)
    mean, std = rng.standard_normal(dims.shape), rng.uniform(0.5, 2.0, dims.shape)
    got = segment_hand_share(x, dims, mean, std, SEGMENT)
    tensors = (torch.from_numpy(v) for v in (x, dims, mean, std))
    expected = segment_hand_share(*tensors, SEGMENT)
    assert got.shape == (3, -(-frames // SEGMENT))
    np.testing.assert_allclose(got, expected.numpy(), atol=1e-12)


def test_it_reads_which_arm_turns_in_each_segment() -> None:
    rng = np.random.default_rng(0)
    raw = np.concatenate(
        [
            _turning(SEGMENT, 0.0, 3.0, rng),  # right arm only
            _turning(SEGMENT, 2.0, 0.0, rng),  # left arm only
            _turning(SEGMENT, 1.5, 1.5, rng),  # both alike
            _turning(SEGMENT, 0.0, 0.0, rng),  # still
            _turning(10, 1.0, 3.0, rng),  # a shorter last segment, mostly right
        ]
    )
    norm = Normalizer.from_data(raw)
    share = segment_hand_share(norm.apply(raw), *hand_reading(NAMES, LAYOUT, norm), SEGMENT)
    half = HAND_GAIN / 2
    assert share[0] == pytest.approx(half, abs=1e-3) and share[1] == pytest.approx(-half, abs=1e-3)
    assert share[2] == pytest.approx(0.0, abs=1e-3) and share[3] == pytest.approx(0.0, abs=1e-4)
    assert share[4] == pytest.approx(HAND_GAIN * (0.75 - 0.5), abs=1e-2)


def test_indices_are_the_arm_joints_angular_velocities() -> None:
    dims = hand_feature_dims(NAMES, LAYOUT)
    start = LAYOUT.angular_velocities.start
    left_upper = start + 3 * NAMES.index("LeftUpperArm")
    right_lower = start + 3 * NAMES.index("RightLowerArm")
    assert dims.shape == (2, 6) and list(dims[0, :3]) == [left_upper, left_upper + 1, left_upper + 2]
    assert list(dims[1, 3:]) == [right_lower, right_lower + 1, right_lower + 2]


def test_a_skeleton_without_arms_is_a_clear_error() -> None:
    names = ("Hips", "Chest", "LeftUpperArm", "Head")
    with pytest.raises(GesturecastError, match="LeftLowerArm, RightUpperArm, RightLowerArm, which the skeleton lacks"):
        hand_feature_dims(names, FeatureLayout(len(names), root_joint="Chest"))
