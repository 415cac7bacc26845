"""The gaze target on a real ARCTIC sentence: the face the engine publishes looks where it is told (x = 1: lookLeft,
the avatar's own left; y = 1: lookUp) on average over 3 s, moves there without a jump when the target changes
mid-stream, leaves the mouth and the blinks alone, and refuses bad values."""

from __future__ import annotations

import numpy as np
import pytest

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.core.expressions import FACE_NAMES
from gesturecast.model.features.audio_io import load_audio
from gesturecast.stream.live.face import LiveFace
from helpers.data import ARCTIC

FPS = 30.0
LOOKS = [FACE_NAMES.index(name) for name in ("lookUp", "lookDown", "lookLeft", "lookRight")]
UP, DOWN, LEFT, RIGHT = range(4)


def faces(targets: list[tuple[float, float]], start: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """The face of each frame of a0009 (looped), frame k filled with the gaze target targets[k]."""
    speech = np.tile(load_audio(ARCTIC[1]), 2)
    face = LiveFace(FPS, seed=4, gaze=start)
    out = np.zeros((len(targets), len(FACE_NAMES)), dtype=np.float32)
    block = int(16000 / FPS)
    for index, target in enumerate(targets):
        face.hear(speech[index * block : (index + 1) * block])
        face.set_gaze(*target)
        face.fill(index, out[index])
    return out


@pytest.mark.parametrize(
    ("target", "dominant"), [((1.0, 0.0), LEFT), ((-1.0, 0.0), RIGHT), ((0.0, 1.0), UP), ((0.0, -1.0), DOWN)]
)
def test_the_face_looks_at_the_target(target: tuple[float, float], dominant: int) -> None:
    looks = faces([target] * int(3 * FPS), start=target)[:, LOOKS]
    means = looks.mean(axis=0)
    assert means[dominant] > 0.8 and np.delete(means, dominant).max() < 0.15, means


def test_a_change_mid_stream_is_smooth_and_leaves_the_mouth_alone() -> None:
    frames = int(3 * FPS)
    camera = faces([(0.0, 0.0)] * frames)
    moved = faces([(0.0, 0.0)] * 30 + [(0.6, 0.6)] * (frames - 30))
    np.testing.assert_array_equal(moved[:30], camera[:30])
    others = [index for index in range(len(FACE_NAMES)) if index not in LOOKS]
    np.testing.assert_array_equal(moved[:, others], camera[:, others])
    looks = moved[:, LOOKS]
    assert np.abs(np.diff(looks, axis=0)).max() < 0.5  # no jump
    assert looks[40:, LEFT].mean() > 0.5 and looks[40:, UP].mean() > 0.45


@pytest.mark.parametrize("bad", [(1.01, 0.0), (0.0, -1.5), (float("nan"), 0.0), (0.0, float("inf"))])
def test_bad_targets_are_refused(bad: tuple[float, float]) -> None:
    face = LiveFace(FPS)
    with pytest.raises(GesturecastError, match=r"gaze x and y must be numbers from -1 to 1"):
        face.set_gaze(*bad)
    with pytest.raises(GesturecastError, match="gaze x and y must be"):
        LiveFace(FPS, gaze=bad)
    assert face.gaze == (0.0, 0.0)
