"""Causal visemes from speech features: the five VRM vowels and an overall mouth opening, per 30 fps frame.

Input per frame: the 81 speech features (80 log-mel bands + log energy, model/features/speech_features.py) of the
50 ms of audio that ends at the frame, nothing later, without the causal loudness gain (the opening reads the
voice's own level); live, `window_cues` computes the same cues straight from the samples. Rules, not a network:
- Openness follows the energy of the low bands (150–1200 Hz, where vowels carry their energy; fricatives, whose
  energy is high, open the mouth less), mapped from a gate to the speaker's running peak in dB. The gate sits
  GATE_BELOW_PEAK_DB under the peak and at least FLOOR_MARGIN_DB over the running noise floor, so silence and
  room tone keep the mouth shut and a quiet microphone opens it as far as a loud one.
- The vowel comes from two formant-like cues of the spectral shape: F1, the power-weighted centre of the bands in
  200–900 Hz (high for a and o, low for i and u), and F2, that of the bands in 800–2800 Hz after a 6 dB/octave
  pre-emphasis (which undoes the voice's spectral tilt; high for i and e, low for u and o). Each vowel has a
  prototype (F1, F2); the weights are a softmax of minus the squared scaled distances, so they sum to one.
- Smoothing: openness with a fast attack and a slower release, then a second one-pole stage (no 30 Hz chatter);
  the vowel mix with a one-pole that only moves while the mouth is open (a pause keeps the last shape).
The outputs are the vowel weights times the openness (`aa ih ou ee oh`) and the openness itself, all in [0, 1].
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from gesturecast.model.core.expressions import VOWELS
from gesturecast.model.features.mel import mel_frequencies
from gesturecast.model.features.speech_features import (
    SpeechFeatureConfig,
    _analysis,
    mel_frames,
    pose_frame_index,
)

#: Bands whose energy opens the mouth (Hz).
OPEN_BAND_HZ = (150.0, 1200.0)
#: Bands whose power-weighted centre estimates F1 (Hz; no pre-emphasis: F1 is the strongest formant).
F1_BAND_HZ = (200.0, 900.0)
#: Bands whose pre-emphasised power-weighted centre estimates F2 (Hz).
F2_BAND_HZ = (800.0, 2800.0)
#: Band power of a 50 ms Hann-windowed frame over the mean square of its samples, in dB (N * sum(w^2) / 2):
#: subtracted so levels read as RMS dBFS.
POWER_TO_DBFS = 10.0 * math.log10(800 * 300 / 2)
#: Floor of the open-band level (digital silence).
SILENCE_DBFS = -120.0
#: The mouth starts opening this far under the running peak (dB) ...
GATE_BELOW_PEAK_DB = 28.0
#: ... and never less than this far over the running noise floor (dB).
FLOOR_MARGIN_DB = 10.0
#: Fully open this far under the running peak (dB).
FULL_BELOW_PEAK_DB = 4.0
#: The running peak falls this fast while the speech is quieter (dB/s); the floor rises this fast (dB/s).
PEAK_FALL_DB_S = 1.5
FLOOR_RISE_DB_S = 6.0
#: Where peak and floor start (dBFS): a typical voice and a quiet room.
START_PEAK_DB = -25.0
START_FLOOR_DB = -75.0
#: Smoothing time constants (s): openness attack and release, its second stage, the vowel mix.
ATTACK_S = 0.025
RELEASE_S = 0.035
SECOND_STAGE_S = 0.020
VOWEL_S = 0.020
#: Prototype cues (F1, F2) of each vowel, in VOWELS order (aa ih ou ee oh), in Hz. Set between two references:
#: where these cues put steady synthetic vowels (a 120 Hz pulse train through resonators) of the formants
#: aa (750, 1300), an open central a; ih (280, 2300); ou (320, 870); ee (500, 1850); oh (550, 850), and the mean
#: cues of each class in one labelled ARCTIC sentence (arctic_a0009), then moved by hand, within 60 Hz and 150 Hz,
#: until both are read right: so the figures scripts/face_check.py prints for a0009 are in-sample.
PROTOTYPES = np.array([[630.0, 1240.0], [330.0, 2440.0], [400.0, 890.0], [440.0, 1860.0], [650.0, 880.0]])
CUE_SCALE = np.array([80.0, 250.0])
_LOGIT_WEIGHTS = (2.0 * PROTOTYPES / CUE_SCALE**2).T
_LOGIT_BIAS = -((PROTOTYPES / CUE_SCALE) ** 2).sum(axis=1)
#: Openness under which the vowel mix holds still.
VOICED_OPEN = 0.1
_DB = 10.0 / math.log(10.0)  # natural-log power to dB
DEFAULT_CONFIG = SpeechFeatureConfig()


@lru_cache(maxsize=4)
def cue_matrices(cfg: SpeechFeatureConfig = DEFAULT_CONFIG) -> tuple[np.ndarray, np.ndarray]:
    """The five band sums the cues are made of, as matrices computed once: (5, n_mels) over mel band powers and
    the same through the mel filterbank, (5, n_fft/2+1) over a power spectrum. Rows: open-band power, then for F1
    and for F2 the pre-emphasised power weighted by the bands' centre frequencies and the pre-emphasised power."""
    centres = mel_frequencies(cfg.n_mels + 2, cfg.fmin, cfg.fmax)[1:-1]
    emphasis = (centres / 1000.0) ** 2

    def between(band: tuple[float, float]) -> np.ndarray:
        return ((centres >= band[0]) & (centres <= band[1])).astype(np.float64)

    f1, f2 = between(F1_BAND_HZ), between(F2_BAND_HZ) * emphasis
    bands = np.stack([between(OPEN_BAND_HZ), f1 * centres, f1, f2 * centres, f2])
    spectrum = bands @ _analysis(cfg)[1][: cfg.n_mels]
    bands.setflags(write=False)
    spectrum.setflags(write=False)
    return bands, spectrum


def cues_from_sums(sums: np.ndarray) -> np.ndarray:
    """(..., 3) cues from the five band sums (..., 5): open-band level (dBFS), F1 and F2 estimates (Hz)."""
    level = np.maximum(_DB * np.log(sums[..., 0] + 1e-30) - POWER_TO_DBFS, SILENCE_DBFS)
    f1 = sums[..., 1] / np.maximum(sums[..., 2], 1e-30)
    f2 = sums[..., 3] / np.maximum(sums[..., 4], 1e-30)
    return np.stack([level, f1, f2], axis=-1)


def spectral_cues(features: np.ndarray, cfg: SpeechFeatureConfig = DEFAULT_CONFIG) -> np.ndarray:
    """(..., 3) cues of speech features (..., 81): open-band level (dBFS), F1 and F2 estimates (Hz)."""
    power = np.exp(np.asarray(features, dtype=np.float64)[..., : cfg.n_mels])
    return cues_from_sums(power @ cue_matrices(cfg)[0].T)


def window_cues(window: np.ndarray, cfg: SpeechFeatureConfig = DEFAULT_CONFIG) -> np.ndarray:
    """(3,) cues of the last n_fft samples, straight from their power spectrum: `spectral_cues` of their features
    without building the 81 of them (the live path's per-frame cost; the few scalars in plain floats)."""
    spectrum = np.fft.rfft(window * _analysis(cfg)[0])
    open_, f1_num, f1_den, f2_num, f2_den = (cue_matrices(cfg)[1] @ (spectrum.real**2 + spectrum.imag**2)).tolist()
    level = max(_DB * math.log(open_ + 1e-30) - POWER_TO_DBFS, SILENCE_DBFS)
    return np.array([level, f1_num / max(f1_den, 1e-30), f2_num / max(f2_den, 1e-30)])


def vowel_weights(cues: np.ndarray) -> np.ndarray:
    """(..., 5) weights of aa ih ou ee oh (summing to one) from cues (..., 3): the softmax of minus the squared scaled
    distances to the prototypes, expanded so that it is one product (the cue's own square cancels out)."""
    logits = cues[..., 1:] @ _LOGIT_WEIGHTS + _LOGIT_BIAS
    weights = np.exp(logits - logits.max(axis=-1, keepdims=True))
    return weights / weights.sum(axis=-1, keepdims=True)


def _alpha(tau: float, fps: float) -> float:
    """The one-pole coefficient of time constant `tau` at `fps`."""
    return 1.0 - math.exp(-1.0 / (fps * tau))


class VisemeTracker:
    """The causal viseme rules of one stream: `step` one frame's features, read aa ih ou ee oh and the opening."""

    def __init__(self, fps: float = 30.0, cfg: SpeechFeatureConfig = DEFAULT_CONFIG) -> None:
        self.cfg, self.fps = cfg, fps
        self._attack, self._release = _alpha(ATTACK_S, fps), _alpha(RELEASE_S, fps)
        self._second, self._vowel_rate = _alpha(SECOND_STAGE_S, fps), _alpha(VOWEL_S, fps)
        self._fall, self._rise = PEAK_FALL_DB_S / fps, FLOOR_RISE_DB_S / fps
        self.out = np.zeros(len(VOWELS) + 1)  # aa ih ou ee oh, then the opening
        self.reset()

    def reset(self) -> None:
        """Back to a closed mouth and the starting peak and floor."""
        self.peak, self.floor = START_PEAK_DB, START_FLOOR_DB
        self._open = self._open2 = 0.0
        self._mix = np.full(len(VOWELS), 1.0 / len(VOWELS))
        self.out[:] = 0.0

    def step(self, cues: np.ndarray) -> np.ndarray:
        """Advance by one frame's cues (3,) (`spectral_cues` or `window_cues`); returns `out` (in place, not a copy)."""
        level = float(cues[0])
        self._track(level)
        gate = max(self.peak - GATE_BELOW_PEAK_DB, self.floor + FLOOR_MARGIN_DB)
        full = max(self.peak - FULL_BELOW_PEAK_DB, gate + 1.0)
        target = min(max((level - gate) / (full - gate), 0.0), 1.0)
        rate = self._attack if target > self._open else self._release
        self._open += rate * (target - self._open)
        self._open2 += self._second * (self._open - self._open2)
        if target > VOICED_OPEN:
            self._mix += self._vowel_rate * (vowel_weights(cues) - self._mix)
        opening = min(max(self._open2, 0.0), 1.0)
        self.out[: len(VOWELS)] = self._mix * opening
        self.out[len(VOWELS)] = opening
        return self.out

    def _track(self, level: float) -> None:
        """Move the running peak (jumps up, falls slowly) and noise floor (drops at once, rises slowly)."""
        self.peak = level if level > self.peak else max(self.peak - self._fall, self.floor + GATE_BELOW_PEAK_DB)
        self.floor = level if level < self.floor else min(self.floor + self._rise, self.peak - GATE_BELOW_PEAK_DB)


def track_visemes(features: np.ndarray, fps: float = 30.0) -> np.ndarray:
    """(K, 6) outputs of a VisemeTracker run over K frames of speech features (offline measuring and tests)."""
    tracker, cues = VisemeTracker(fps), spectral_cues(features)
    return np.stack([tracker.step(row).copy() for row in cues]) if len(cues) else np.zeros((0, len(VOWELS) + 1))


def face_frame_features(samples: np.ndarray, frames: int, cfg: SpeechFeatureConfig = DEFAULT_CONFIG) -> np.ndarray:
    """(frames, 81) features (no loudness gain) of pose frames 0..frames-1 of a whole signal, each the mel frame that
    completes it: the offline twin of `window_cues` at every frame's last sample."""
    return mel_frames(samples, cfg)[pose_frame_index(np.arange(frames), cfg)[1]]
