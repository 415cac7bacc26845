"""Silence per pose frame, from the raw input level: what the listening state and the hold in pauses both read.

A frame's level is the RMS dBFS of the n_fft raw samples that end where the frame's audio ends (before any
loudness gain, so it reads the voice as the microphone gives it). A frame at or under the gate is silent. The gate
is SPEECH_DBFS, or NOISE_MARGIN_DB above the room's noise floor when that is louder (a microphone's room tone would
otherwise count as speech for ever): the floor follows the level down at once and up by at most FLOOR_RISE_DB_S,
so the dips between words keep it at the room tone. Offline generation computes the same levels from the whole
signal (`frame_levels`) as a stream does chunk by chunk (`audio_levels`), so both see the same silences.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gesturecast.model.features.speech_features import SpeechFeatureConfig, samples_needed
from gesturecast.model.features.visemes import GATE_BELOW_PEAK_DB, START_PEAK_DB

#: Floor of the reported audio level (digital silence).
SILENCE_DBFS = -120.0
#: A frame louder than this (dBFS) is speech: where the face's mouth gate starts (model/features/visemes.py).
SPEECH_DBFS = START_PEAK_DB - GATE_BELOW_PEAK_DB
#: How far above the noise floor (dB) a frame must be to count as speech, how fast (dB/s) the floor may rise,
#: and the loudest floor (dBFS) it may reach (steady noise louder than that is not taken for a room's tone).
NOISE_MARGIN_DB = 9.0
FLOOR_RISE_DB_S = 6.0
MAX_FLOOR_DBFS = -42.0


def audio_levels(tail: np.ndarray, chunk: np.ndarray, ends: Sequence[int]) -> np.ndarray:
    """RMS dBFS of the len(tail) samples ending at each of `ends` (indices into tail ++ chunk)."""
    window = tail.shape[0]
    buffer = np.concatenate([tail, chunk])
    # one dot product per end: a frame brings one or two ends, so this beats a running sum over the chunk
    segments = (buffer[end - window : end] for end in (min(max(int(e), window), buffer.shape[0]) for e in ends))
    mean_square = np.array([np.dot(segment, segment) for segment in segments], dtype=np.float64) / window
    return np.maximum(10.0 * np.log10(np.maximum(mean_square, 1e-30)), SILENCE_DBFS)


def frame_levels(audio: np.ndarray, frames: int, cfg: SpeechFeatureConfig) -> np.ndarray:
    """The level (dBFS) of each of the first `frames` pose frames of a whole 16 kHz mono signal: what a stream of
    it reports, its history starting in digital silence."""
    ends = samples_needed(np.arange(frames), cfg) + cfg.n_fft
    return audio_levels(np.zeros(cfg.n_fft), np.asarray(audio, dtype=np.float64).reshape(-1), ends)


class SilenceTracker:
    """How long one stream has been silent, from its frames' levels: `entered` once more than `enter_s` seconds of
    continuous silence have been heard, until the first speech frame (the count stops there, so nothing grows)."""

    def __init__(self, fps: float, enter_s: float) -> None:
        self._enter = round(enter_s * fps)
        self._rise = FLOOR_RISE_DB_S / fps
        self.reset()

    def reset(self) -> None:
        """No silence counted, the noise floor below the fixed gate."""
        self.silent_frames = 0
        self.entered = False
        self.floor = SPEECH_DBFS - NOISE_MARGIN_DB

    @property
    def gate(self) -> float:
        """The level (dBFS) above which a frame is speech: SPEECH_DBFS, or NOISE_MARGIN_DB over a louder floor."""
        return max(SPEECH_DBFS, self.floor + NOISE_MARGIN_DB)

    def step(self, level: float) -> bool:
        """One frame of audio level (dBFS); returns whether more than `enter_s` of continuous silence ends here."""
        self.floor = min(level, self.floor + self._rise, MAX_FLOOR_DBFS)
        self.silent_frames = 0 if level > self.gate else min(self.silent_frames + 1, self._enter + 1)
        self.entered = self.silent_frames > self._enter
        return self.entered
