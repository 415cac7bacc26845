"""The mouth gain on a real ARCTIC sentence: it multiplies the visemes and the mouth opening of the face the engine
publishes (clipped to [0, 1]), leaves blinks and gaze alone, can change between frames, and refuses bad values."""

from __future__ import annotations

import numpy as np
import pytest

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.core.expressions import FACE_NAMES, VOWELS
from gesturecast.model.features.audio_io import load_audio
from gesturecast.stream.live.face import LiveFace
from helpers.data import ARCTIC

FPS = 30.0
MOUTH = [FACE_NAMES.index(name) for name in (*VOWELS, "mouthOpen")]
OTHERS = [index for index in range(len(FACE_NAMES)) if index not in MOUTH]


def faces(gains: list[float]) -> np.ndarray:
    """The face of every frame of a0009 (F frames, len(FACE_NAMES)), frame k filled at mouth gain gains[k]."""
    speech = load_audio(ARCTIC[1])
    face = LiveFace(FPS, seed=3)
    out = np.zeros((len(gains), len(FACE_NAMES)), dtype=np.float32)
    block = int(16000 / FPS)
    for index, gain in enumerate(gains):
        face.hear(speech[index * block : (index + 1) * block])
        face.set_mouth_gain(gain)
        face.fill(index, out[index])
    return out


def test_the_gain_scales_the_mouth_only_and_clips() -> None:
    frames = int(load_audio(ARCTIC[1]).shape[0] / 16000 * FPS) - 1
    plain = faces([1.0] * frames)
    assert plain[:, MOUTH].max() > 0.3  # the mouth opens on the speech
    doubled, shut = faces([2.0] * frames), faces([0.0] * frames)
    np.testing.assert_allclose(doubled[:, MOUTH], np.clip(2.0 * plain[:, MOUTH], 0.0, 1.0), atol=1e-6)
    assert (doubled[:, MOUTH] == 1.0).any()  # some values were clipped
    assert (shut[:, MOUTH] == 0.0).all()
    np.testing.assert_array_equal(doubled[:, OTHERS], plain[:, OTHERS])
    np.testing.assert_array_equal(shut[:, OTHERS], plain[:, OTHERS])
    switched = faces([1.0] * (frames // 2) + [0.5] * (frames - frames // 2))
    np.testing.assert_array_equal(switched[: frames // 2], plain[: frames // 2])
    np.testing.assert_allclose(switched[frames // 2 :, MOUTH], 0.5 * plain[frames // 2 :, MOUTH], atol=1e-6)


@pytest.mark.parametrize("bad", [-0.1, 2.01, float("nan"), float("inf")])
def test_bad_gains_are_refused(bad: float) -> None:
    face = LiveFace(FPS)
    with pytest.raises(GesturecastError, match=r"mouth gain must be a number from 0 to 2"):
        face.set_mouth_gain(bad)
    with pytest.raises(GesturecastError, match="mouth gain must be"):
        LiveFace(FPS, mouth_gain=bad)
    assert face.mouth_gain == 1.0
