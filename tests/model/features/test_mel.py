"""The numpy window and mel filterbank are librosa's, bit for bit (librosa imported here only, as the reference)."""

from __future__ import annotations

import librosa
import numpy as np
import pytest

from gesturecast.model.features.mel import hann_window, hz_to_mel, mel_filterbank, mel_frequencies, mel_to_hz


@pytest.mark.parametrize("n", [7, 512, 800, 1024])
def test_the_window_is_librosas(n: int) -> None:
    np.testing.assert_array_equal(hann_window(n), librosa.filters.get_window("hann", n, fftbins=True))


@pytest.mark.parametrize(
    ("sr", "n_fft", "n_mels", "fmin", "fmax"),
    [(16000, 800, 80, 0.0, 8000.0), (22050, 1024, 40, 50.0, 7000.0), (16000, 512, 26, 300.0, 3400.0)],
)
def test_the_filterbank_is_librosas(sr: int, n_fft: int, n_mels: int, fmin: float, fmax: float) -> None:
    want = librosa.filters.mel(sr=sr, n_fft=n_fft, n_mels=n_mels, fmin=fmin, fmax=fmax, dtype=np.float64)
    np.testing.assert_array_equal(mel_filterbank(sr, n_fft, n_mels, fmin, fmax), want)
    np.testing.assert_array_equal(
        mel_frequencies(n_mels + 2, fmin, fmax), librosa.mel_frequencies(n_mels + 2, fmin=fmin, fmax=fmax)
    )


def test_the_scale_round_trips_across_its_break() -> None:
    hz = np.array([0.0, 200.0, 999.0, 1000.0, 1001.0, 4000.0, 8000.0])
    np.testing.assert_allclose(mel_to_hz(hz_to_mel(hz)), hz, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(hz_to_mel(hz), librosa.hz_to_mel(hz), rtol=1e-12)
