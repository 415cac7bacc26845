"""Causal visemes: silence shuts the mouth, loudness opens it, the output is smooth, the vowel follows formants,
and the live path (LiveFace, any block size) equals the offline features and never looks ahead."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
import soundfile as sf

from gesturecast.model.core.expressions import FACE_INDEX, VOWELS
from gesturecast.model.features.speech_features import SpeechFeatureConfig, num_frames, pose_frame_index
from gesturecast.model.features.visemes import (
    VisemeTracker,
    face_frame_features,
    spectral_cues,
    track_visemes,
    window_cues,
)
from gesturecast.stream.live.face import LiveFace
from helpers.data import ARCTIC, SR, room_tone

CFG = SpeechFeatureConfig()
OPEN = len(VOWELS)  # the opening's column in track_visemes


def visemes(signal: np.ndarray) -> np.ndarray:
    """(K, 6) tracker outputs of a whole signal."""
    return track_visemes(face_frame_features(signal, num_frames(len(signal), CFG)))


def speech() -> np.ndarray:
    return sf.read(ARCTIC[1], dtype="float64")[0]


def live_values(signal: np.ndarray, blocks: list[int]) -> np.ndarray:
    """Every frame's face through LiveFace fed in blocks of the given sizes (cycled), as the engine feeds it."""
    face, frames = LiveFace(30), num_frames(len(signal), CFG)
    needed = pose_frame_index(np.arange(frames), CFG)[1] * CFG.hop
    out, k, start, turn = np.zeros((frames, len(face.values))), 0, 0, 0
    while start < len(signal):
        chunk = signal[start : start + blocks[turn % len(blocks)]]
        face.hear(chunk)
        start, turn = start + len(chunk), turn + 1
        while k < frames and needed[k] <= start:
            face.fill(k, out[k])
            k += 1
    return out


def test_silence_and_room_tone_keep_the_mouth_shut() -> None:
    for signal in (np.zeros(3 * SR), room_tone(3.0).astype(np.float64)):
        assert visemes(signal).max() <= 1e-9


def test_the_mouth_opens_on_speech_and_closes_after_it() -> None:
    signal = np.concatenate([speech(), room_tone(1.0)])
    out = visemes(signal)
    speech_frames = len(speech()) * 30 // SR
    assert out[:speech_frames, OPEN].max() > 0.9
    assert out[speech_frames + 4 :, OPEN].max() <= 0.05  # shut within ~0.13 s of the speech's end


def test_louder_speech_opens_the_mouth_wider() -> None:
    loud = speech()
    out = visemes(np.concatenate([loud, loud * 0.25]))
    half = len(loud) * 30 // SR
    assert out[half:, OPEN].mean() < 0.8 * out[:half, OPEN].mean()
    tone = np.sin(2 * np.pi * 220 * np.arange(3 * SR) / SR) * np.linspace(0.001, 0.3, 3 * SR)
    opening = visemes(tone)[:, OPEN]
    assert opening[-1] > 0.9 and np.all(np.diff(opening[30:]) >= -1e-3)  # a rising tone opens it steadily


def test_outputs_are_bounded_smooth_and_vowels_sum_to_the_opening() -> None:
    out = visemes(np.concatenate([speech(), room_tone(0.5), speech()]))
    assert out.min() >= 0.0 and out.max() <= 1.0
    np.testing.assert_allclose(out[:, :OPEN].sum(axis=1), out[:, OPEN], atol=1e-9)
    step = np.diff(out[:, OPEN])
    moving = np.abs(step) > 0.005
    flips = (step[1:] * step[:-1] < 0) & moving[1:] & moving[:-1]
    assert (flips[1:] & flips[:-1]).mean() < 0.03  # the change rarely flips sign two frames running


def formant_vowel(f1: float, f2: float, seconds: float = 0.6) -> np.ndarray:
    """A steady synthetic vowel: a 120 Hz pulse train through two resonators at F1 and F2 (and a fixed F3)."""
    signal = np.zeros(int(seconds * SR))
    signal[:: SR // 120] = 1.0
    for formant, bandwidth in ((f1, 80.0), (f2, 120.0), (2800.0, 200.0)):
        radius = np.exp(-np.pi * bandwidth / SR)
        signal = scipy.signal.lfilter([1.0], [1.0, -2 * radius * np.cos(2 * np.pi * formant / SR), radius**2], signal)
    return 0.1 * signal / np.abs(signal).max()


@pytest.mark.parametrize(
    ("vowel", "f1", "f2"),
    [("aa", 750, 1300), ("ih", 280, 2300), ("ou", 320, 870), ("ee", 500, 1850), ("oh", 550, 850)],
)
def test_the_dominant_vowel_follows_the_formants(vowel: str, f1: float, f2: float) -> None:
    out = visemes(formant_vowel(f1, f2))
    assert VOWELS[int(out[-5:, :OPEN].mean(axis=0).argmax())] == vowel


def test_live_cues_equal_the_offline_features() -> None:
    signal = speech()
    frames = num_frames(len(signal), CFG)
    ends = pose_frame_index(np.arange(frames), CFG)[1] * CFG.hop
    face, live, k = LiveFace(30), [], 0
    for start in range(0, len(signal), 533):
        face.hear(signal[start : start + 533])
        while k < frames and ends[k] <= start + 533:
            live.append(window_cues(face.window(int(ends[k]))))
            k += 1
    offline = spectral_cues(face_frame_features(signal, frames))
    # frame 0 has no audio yet; quiet frames differ by the offline features' 1e-10 floor per band
    np.testing.assert_allclose(np.stack(live)[1:], offline[1:], rtol=1e-3)


def test_any_block_size_gives_the_same_face() -> None:
    signal = np.concatenate([speech(), room_tone(0.7)])
    reference = live_values(signal, [160])
    for blocks in ([1, 533, 4096], [7919], [SR]):
        np.testing.assert_allclose(live_values(signal, blocks), reference, atol=1e-12)
    offline = visemes(signal)
    np.testing.assert_allclose(reference[:, [FACE_INDEX[v] for v in VOWELS]], offline[:, :OPEN], atol=1e-6)


def test_no_look_ahead() -> None:
    signal = np.concatenate([speech(), room_tone(0.5)])
    cut = len(signal) // 2
    changed = signal.copy()
    changed[cut:] = np.random.default_rng(0).normal(0.0, 0.3, len(signal) - cut)
    before = int(np.searchsorted(pose_frame_index(np.arange(num_frames(len(signal), CFG)), CFG)[1] * CFG.hop, cut + 1))
    np.testing.assert_array_equal(live_values(signal, [533])[:before], live_values(changed, [533])[:before])


def test_tracker_state_is_fixed_and_resets() -> None:
    tracker = VisemeTracker()
    cues = spectral_cues(face_frame_features(speech(), 60))
    first = np.stack([tracker.step(row).copy() for row in cues])
    out = tracker.out
    tracker.reset()
    again = np.stack([tracker.step(row).copy() for row in cues])
    assert tracker.out is out
    np.testing.assert_array_equal(first, again)


def test_non_finite_samples_are_heard_as_silence() -> None:
    signal = np.concatenate([speech(), room_tone(0.5)])
    broken = signal.copy()
    broken[SR : SR + 100] = np.nan
    broken[SR + 200] = np.inf
    values = live_values(broken, [533])
    assert np.isfinite(values).all() and values[-1, FACE_INDEX["mouthOpen"]] <= 0.05
