"""The real-speech signal: clips placed between noise-filled pauses, and which speed samples fall in speech."""

from __future__ import annotations

import numpy as np

from gesturecast.model.evaluation.real_speech import real_speech_signal, speaking_mask

FPS = 30.0


def test_real_speech_signal_places_clips_between_noise_pauses():
    sr = 1000
    clips = [np.full(500, 0.5), np.full(300, -0.5)]
    clips[0][:100] = 0.01
    signal, spans = real_speech_signal(clips, gap_s=1.0, sr=sr)
    assert len(signal) == 1000 * 3 + 800
    assert spans == [(1.0, 1.5), (2.5, 2.8)]
    np.testing.assert_allclose(signal[1000:1500], clips[0].astype(np.float32))
    assert 0.0 < np.std(signal[:1000]) < 0.05
    mask = speaking_mask(spans, 120, FPS)
    assert mask.sum() == 15 + 9 and mask[30] and not mask[29] and mask[80] and not mask[90]
