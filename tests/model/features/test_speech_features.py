"""Speech features: streaming == offline for any chunking, causal framing, 30 fps timing, resampled input.

Tolerance for streaming vs offline: rtol = atol = 1e-5 on the float32 log features (values within
about ±25, so this is a few float32 ulps; both paths compute in float64).
"""

from __future__ import annotations

from pathlib import Path

import librosa
import numpy as np
import pytest
import soundfile as sf
import soxr

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.features.speech_features import (
    LOG_EPS,
    SpeechFeatureConfig,
    StreamingSpeechFeatures,
    frame_times,
    mel_frames,
    num_frames,
    push_many,
    resample_to_fps,
    samples_needed,
    speech_features,
)
from helpers.chunks import next_chunks
from helpers.data import real_speech

TOL = {"rtol": 1e-5, "atol": 1e-5}
CFG = SpeechFeatureConfig()
NO_GAIN = SpeechFeatureConfig(causal_gain=False)
SHORT = ["speech/arctic_a0007.wav", "speech/arctic_a0009.wav"]


def _stream(x: np.ndarray, sizes: list[int] | np.ndarray, cfg: SpeechFeatureConfig = CFG) -> np.ndarray:
    """Push x through a fresh StreamingSpeechFeatures in chunks of the given sizes (cycled)."""
    s = StreamingSpeechFeatures(cfg)
    out, i, n = [], 0, 0
    while i < len(x):
        size = int(sizes[n % len(sizes)])
        out.append(s.push(x[i : i + size]))
        i, n = i + size, n + 1
    assert s.frames_emitted == sum(len(o) for o in out)
    return np.concatenate(out)


@pytest.fixture(scope="module")
def long_audio() -> np.ndarray:
    """68.8 s of real speech (2065 frames at 30 fps): the ARCTIC sentences in turn with pauses, after 2.5 s of
    digital silence, as a take starts."""
    return real_speech(2065 / 30, lead=2.5)


@pytest.mark.parametrize("chunk", [1, 160, 533, 4096])
@pytest.mark.parametrize("name", SHORT)
def test_streaming_equals_offline_short(data_dir: Path, name: str, chunk: int) -> None:
    x = load_audio(data_dir / name)
    offline = speech_features(x, CFG)
    assert offline.shape == (num_frames(len(x)), 81) and offline.dtype == np.float32
    np.testing.assert_allclose(_stream(x, [chunk]), offline, **TOL)


@pytest.mark.parametrize("chunk", [160, 533, 4096])
def test_streaming_equals_offline_long(long_audio: np.ndarray, chunk: int) -> None:
    offline = speech_features(long_audio, CFG)
    assert offline.shape == (2065, 81)  # 68.83 s at 30 fps
    np.testing.assert_allclose(_stream(long_audio, [chunk]), offline, **TOL)


def test_streaming_random_chunks_incl_single_samples(long_audio: np.ndarray) -> None:
    """Chunk size 1 over all 68.8 s takes ≈30 s in Python, so: a random mix with 1s on a 5 s excerpt."""
    x = long_audio[20 * 16000 : 25 * 16000]
    sizes = np.random.default_rng(7).choice([1, 1, 1, 2, 3, 17, 199, 200, 201, 533, 1600, 4096], size=400)
    for cfg in (CFG, NO_GAIN):
        np.testing.assert_allclose(_stream(x, sizes, cfg), speech_features(x, cfg), **TOL)


def test_push_many_equals_each_stream_alone(long_audio: np.ndarray) -> None:
    """Three streams fed together in chunks of their own sizes (0 and 1 samples included), one FFT per call."""
    clips = [long_audio[:48000], long_audio[48000:80000] * 0.1, long_audio[16000:64000]]
    sizes = [[533], [0, 1, 1600], [160, 4096]]
    streams = [StreamingSpeechFeatures(CFG) for _ in clips]
    got: list[list[np.ndarray]] = [[] for _ in clips]
    starts, call = [0, 0, 0], 0
    while any(start < len(clip) for start, clip in zip(starts, clips)):
        chunks = next_chunks(clips, sizes, starts, call)
        for k, frames in enumerate(push_many(streams, chunks)):
            got[k].append(frames)
        call += 1
    for k, clip in enumerate(clips):
        np.testing.assert_allclose(np.concatenate(got[k]), _stream(clip, sizes[k] if sizes[k][0] else [1600]), **TOL)
    with pytest.raises(GesturecastError, match="one speech-feature config"):
        push_many([StreamingSpeechFeatures(CFG), StreamingSpeechFeatures(NO_GAIN)], [clips[0][:10]] * 2)


def test_push_many_frames_equal_chunks_at_different_phases_together(long_audio: np.ndarray) -> None:
    """Five streams, each first fed a different lead-in (0-170 samples, so their hop phases differ), then the same
    chunk length for all, as avatars that joined at different times: every stream's frames equal its own push."""
    leads = [0, 37, 100, 170, 1]
    clips = [long_audio[8000 * k : 8000 * k + 40000] for k in range(len(leads))]
    streams = [StreamingSpeechFeatures(CFG) for _ in clips]
    got = [[s.push(clip[:lead])] for s, clip, lead in zip(streams, clips, leads)]
    for start in range(0, 40000, 533):
        chunks = [clip[lead + start : lead + start + 533] for clip, lead in zip(clips, leads)]
        for k, frames in enumerate(push_many(streams, chunks)):
            got[k].append(frames)
    for k, (clip, lead) in enumerate(zip(clips, leads)):
        alone = StreamingSpeechFeatures(CFG)
        want = [alone.push(clip[:lead])] + [alone.push(clip[lead + i : lead + i + 533]) for i in range(0, 40000, 533)]
        assert sum(map(len, want)) > 70
        np.testing.assert_array_equal(np.concatenate(got[k]), np.concatenate(want))


def test_empty_pushes_and_first_frame() -> None:
    s = StreamingSpeechFeatures(NO_GAIN)
    first = s.push(np.zeros(0))
    assert first.shape == (1, 81)  # pose frame 0 needs no audio: the all-zero window
    np.testing.assert_allclose(first, np.log(LOG_EPS), rtol=1e-6)
    assert s.push(np.zeros(0)).shape == (0, 81)
    assert s.push(np.ones(1)).shape == (0, 81)
    s.reset()
    assert s.push(np.zeros(0)).shape == (1, 81)
    assert speech_features(np.zeros(0), NO_GAIN).shape == (1, 81)


def test_framing_equals_librosa_on_zero_prefixed_signal(data_dir: Path) -> None:
    x = load_audio(data_dir / SHORT[1]).astype(np.float64)
    ours = mel_frames(x, NO_GAIN)
    prefixed = np.concatenate([np.zeros(600), x])  # frame t of a 600-zero prefix is our frame j = t + 1
    mel = librosa.feature.melspectrogram(
        y=prefixed, sr=16000, n_fft=800, hop_length=200, window="hann", center=False, power=2.0, n_mels=80
    )
    assert ours.shape[0] == mel.shape[1] + 1
    np.testing.assert_allclose(ours[1:, :80], np.log(mel + LOG_EPS).T, **TOL)
    np.testing.assert_allclose(ours[0], np.log(LOG_EPS))
    centered = librosa.stft(prefixed, n_fft=800, hop_length=200, center=True, pad_mode="constant")
    plain = librosa.stft(prefixed, n_fft=800, hop_length=200, center=False)
    np.testing.assert_allclose(centered[:, 2 : 2 + plain.shape[1]], plain, atol=1e-9)


def test_window_ends_at_hop_times() -> None:
    x = np.zeros(4000)
    x[1234] = 1.0
    energy = mel_frames(x, NO_GAIN)[:, 80]
    touched = np.flatnonzero(energy > np.log(LOG_EPS) + 1.0)
    # frame j covers [200 j - 800, 200 j): it sees sample 1234 for j = 7 … 10
    np.testing.assert_array_equal(touched, [7, 8, 9, 10])


def test_30fps_interpolation_and_frame_count() -> None:
    ramp = np.repeat(np.arange(40.0)[:, None], 81, axis=1)  # mel frame j holds the value j
    k = np.arange(15)
    np.testing.assert_allclose(resample_to_fps(ramp, 15)[:, 0], 8 * k / 3, atol=1e-12)
    needed = samples_needed(np.arange(3000))
    assert np.all(needed - np.arange(3000) * 16000 / 30 < 200 + 1e-9)  # at most one hop of look-ahead
    assert np.all(needed >= np.arange(3000) * 16000 / 30)
    for n in [0, 1, 199, 200, 533, 534, 1000, 1001, 64000, 1101333]:
        count = num_frames(n)
        assert samples_needed(count - 1) <= n < samples_needed(count)
    np.testing.assert_allclose(frame_times(np.array([0, 3, 30])), [0.0, 0.1, 1.0])


@pytest.mark.parametrize("cfg", [CFG, NO_GAIN])
def test_causality(data_dir: Path, cfg: SpeechFeatureConfig) -> None:
    x = load_audio(data_dir / SHORT[0])
    t = 1.5
    y = x.copy()
    y[int(t * 16000) :] += np.random.default_rng(0).standard_normal(len(x) - int(t * 16000)).astype(np.float32) * 0.1
    a, b = speech_features(x, cfg), speech_features(y, cfg)
    before = frame_times(np.arange(len(a))) < t - 200 / 16000
    np.testing.assert_array_equal(a[before], b[before])
    assert np.abs(a[~before] - b[~before]).max() > 0.1
    streamed = _stream(y, [533], cfg)
    np.testing.assert_array_equal(streamed[before], _stream(x, [533], cfg)[before])


@pytest.mark.parametrize("rate", [44100, 48000])
def test_resampled_stereo_input_matches_16k(data_dir: Path, tmp_path: Path, rate: int) -> None:
    """Tolerance (log-mel, mean |Δ| over time per band, top band excluded: soxr's anti-alias filter
    removes it, ≈1.9 nats there): without gain against the exact mono mix 0.75·x, mean over bands
    < 0.02 and every band < 0.3 (measured 0.0024, worst band 78: 0.14); with the causal gain
    against the unscaled original, mean < 0.3 (measured 0.11: the gain's start-up on a 4 s clip)."""
    x = load_audio(data_dir / SHORT[0]).astype(np.float64)
    up = soxr.resample(x, 16000, rate, quality="HQ")
    path = tmp_path / f"stereo_{rate}.wav"
    sf.write(path, np.stack([up, 0.5 * up], axis=1), rate, subtype="FLOAT")
    loaded = load_audio(path)
    assert len(loaded) == len(x)
    no_gain = np.abs(speech_features(loaded, NO_GAIN) - speech_features(0.75 * x, NO_GAIN)).mean(axis=0)
    assert no_gain[:79].mean() < 0.02 and no_gain[:79].max() < 0.3 and no_gain[80] < 0.02, no_gain
    gained = np.abs(speech_features(loaded, CFG) - speech_features(x, CFG)).mean(axis=0)
    assert gained[:79].mean() < 0.3, gained


def test_config_validation() -> None:
    with pytest.raises(GesturecastError):
        SpeechFeatureConfig(hop=1000)
    with pytest.raises(GesturecastError):
        SpeechFeatureConfig(fmax=9000.0)
    with pytest.raises(GesturecastError):
        speech_features(np.array([0.0, np.nan]))
