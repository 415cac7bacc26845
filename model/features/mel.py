"""The analysis window and the Slaney mel filterbank of the speech features, in numpy alone.

They equal librosa's `filters.get_window("hann", n, fftbins=True)`, `mel_frequencies` and `filters.mel` (Slaney
scale and area normalisation, librosa's defaults) to float64 rounding (tests/model/features/test_mel.py), without
importing librosa's filters module, which pulls in `scipy.signal` and costs about a second of a stream's launch.
"""

from __future__ import annotations

import math

import numpy as np

#: The Slaney mel scale: linear below BREAK_HZ (SLANEY_STEP_HZ per mel), logarithmic above it.
SLANEY_STEP_HZ = 200.0 / 3.0
BREAK_HZ = 1000.0
LOG_STEP = math.log(6.4) / 27.0


def hann_window(n: int) -> np.ndarray:
    """The periodic Hann window of n samples (the DFT-even one spectral analysis uses): the first n of a symmetric
    window of n + 1, evaluated as 0.5 + 0.5 cos over -pi..pi, which is how scipy and librosa compute it, bit for bit."""
    return (0.5 + 0.5 * np.cos(np.linspace(-np.pi, np.pi, n + 1)))[:n]


def hz_to_mel(hz: np.ndarray | float) -> np.ndarray:
    """Frequencies in Hz on the Slaney mel scale."""
    hz = np.asarray(hz, dtype=np.float64)
    linear = hz / SLANEY_STEP_HZ
    log = BREAK_HZ / SLANEY_STEP_HZ + np.log(np.maximum(hz, BREAK_HZ) / BREAK_HZ) / LOG_STEP
    return np.where(hz >= BREAK_HZ, log, linear)


def mel_to_hz(mel: np.ndarray | float) -> np.ndarray:
    """Slaney mels back to Hz (the inverse of `hz_to_mel`)."""
    mel = np.asarray(mel, dtype=np.float64)
    corner = BREAK_HZ / SLANEY_STEP_HZ
    log = BREAK_HZ * np.exp(LOG_STEP * (np.maximum(mel, corner) - corner))
    return np.where(mel >= corner, log, SLANEY_STEP_HZ * mel)


def mel_frequencies(count: int, fmin: float, fmax: float) -> np.ndarray:
    """`count` frequencies (Hz) evenly spaced on the mel scale from fmin to fmax, both included."""
    return mel_to_hz(np.linspace(hz_to_mel(fmin), hz_to_mel(fmax), count))


def mel_filterbank(sr: int, n_fft: int, n_mels: int, fmin: float, fmax: float) -> np.ndarray:
    """Triangular mel filters (n_mels, n_fft // 2 + 1) over the one-sided power spectrum, each scaled to unit area
    per Hz of its band (Slaney normalisation)."""
    bins = np.linspace(0.0, sr / 2.0, 1 + n_fft // 2)
    edges = mel_frequencies(n_mels + 2, fmin, fmax)
    widths = np.diff(edges)
    ramps = edges[:, None] - bins[None, :]
    rising = -ramps[:-2] / widths[:-1, None]
    falling = ramps[2:] / widths[1:, None]
    weights = np.maximum(0.0, np.minimum(rising, falling))
    return weights * (2.0 / (edges[2:] - edges[:-2]))[:, None]
