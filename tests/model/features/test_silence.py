"""Frame levels: a window's RMS dBFS, the whole-signal levels equal to those a stream computes chunk by chunk."""

from __future__ import annotations

import numpy as np

from gesturecast.model.features.silence import SILENCE_DBFS, audio_levels, frame_levels
from gesturecast.model.features.speech_features import SpeechFeatureConfig, samples_needed


def test_audio_levels() -> None:
    tail = np.zeros(800)
    chunk = np.full(1600, 0.5)
    levels = audio_levels(tail, chunk, np.array([800, 1200, 1600, 2400]))
    assert levels[0] == SILENCE_DBFS
    np.testing.assert_allclose(
        levels[1:], [20 * np.log10(0.5) - 10 * np.log10(2), 20 * np.log10(0.5), 20 * np.log10(0.5)], atol=1e-9
    )


def test_frame_levels_equal_the_levels_of_a_chunked_stream() -> None:
    cfg = SpeechFeatureConfig(fps=30)
    rng = np.random.default_rng(3)
    audio = np.concatenate([rng.normal(scale=0.1, size=16000), np.zeros(12000), rng.normal(scale=0.01, size=9000)])
    frames = 60
    whole = frame_levels(audio, frames, cfg)
    tail, received, streamed = np.zeros(cfg.n_fft), 0, []
    for start in range(0, audio.shape[0], 777):
        chunk = audio[start : start + 777]
        done = [k for k in range(len(streamed), frames) if samples_needed(k, cfg) <= received + chunk.shape[0]]
        ends = [samples_needed(k, cfg) - (received - cfg.n_fft) for k in done]
        streamed += audio_levels(tail, chunk, ends).tolist()
        tail = np.concatenate([tail, chunk])[-cfg.n_fft :]
        received += chunk.shape[0]
    np.testing.assert_allclose(streamed[:frames], whole, atol=1e-9)
    assert whole[2:25].min() > -25.0 and whole[40:50].max() == SILENCE_DBFS  # speech, then digital silence
