"""Audio input: read any WAV/FLAC file as 16 kHz mono float32, and resample a live stream to 16 kHz.

Both paths use soxr at HQ quality, so a file replayed through the streaming resampler and the
same file loaded whole give (up to soxr's own edge handling) the same samples.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import soundfile as sf
import soxr

from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.core.input_files import require_regular_file

#: The sample rate every model and feature in gesturecast works at.
MODEL_SR = 16000
#: Lowest input rate accepted: below it the 0–4 kHz speech band is already incomplete.
MIN_INPUT_SR = 8000
#: soxr quality preset (HQ: 20-bit precision, ≈10 ms of streaming delay at 16 kHz).
RESAMPLE_QUALITY = "HQ"
#: Shortest input accepted: a pose frame needs about 40 ms of audio at 30 fps, so shorter files yield no motion.
MIN_SECONDS = 0.1
#: Largest peak accepted (float WAVs may exceed full scale 1.0 a little; beyond this the file is not audio).
MAX_PEAK = 1000.0


def to_mono(x: np.ndarray) -> np.ndarray:
    """Mix (frames,) or (frames, channels) audio to mono float64 by averaging the channels."""
    x = np.asarray(x, dtype=np.float64)
    return x if x.ndim == 1 else x.mean(axis=1)


def resample(x: np.ndarray, in_rate: int, out_rate: int = MODEL_SR) -> np.ndarray:
    """Resample a whole mono signal with soxr HQ (identity when the rates already match)."""
    if in_rate == out_rate:
        return np.asarray(x, dtype=np.float64)
    return soxr.resample(np.asarray(x, dtype=np.float64), in_rate, out_rate, quality=RESAMPLE_QUALITY)


def _read(path: Path) -> tuple[np.ndarray, int]:
    """Read all frames of an audio file as (frames, channels) float64, or raise InputFileError."""
    require_regular_file(path)
    if path.stat().st_size == 0:
        raise InputFileError(path, "empty file (0 bytes)")
    try:
        data, rate = sf.read(str(path), dtype="float64", always_2d=True)
    except (sf.LibsndfileError, RuntimeError) as exc:
        raise InputFileError(path, f"not a readable audio file or truncated header ({exc})") from None
    return data, int(rate)


def load_audio(path: str | Path, sr: int = MODEL_SR) -> np.ndarray:
    """Load an audio file as mono float32 at `sr` Hz (channels averaged, soxr HQ resampling).

    Raises InputFileError for a missing, empty, unreadable or truncated file, a file with no
    samples or under MIN_SECONDS, a sample rate below 8 kHz, NaN/infinite samples or a peak above MAX_PEAK.
    """
    path = Path(path)
    data, rate = _read(path)
    if data.shape[0] == 0:
        raise InputFileError(path, "contains no audio samples")
    if rate < MIN_INPUT_SR:
        raise InputFileError(path, f"sample rate {rate} Hz is below the supported minimum of {MIN_INPUT_SR} Hz")
    if not np.isfinite(data).all():
        raise InputFileError(path, "contains NaN or infinite samples")
    if data.shape[0] < MIN_SECONDS * rate:
        raise InputFileError(
            path, f"is {data.shape[0] / rate:.3f} s long: too short to gesture to (at least {MIN_SECONDS:g} s)"
        )
    peak = float(np.abs(data).max())
    if peak > MAX_PEAK:
        raise InputFileError(
            path, f"peak amplitude {peak:.3g} is absurd for audio (full scale is 1.0; above {MAX_PEAK:g} is refused)"
        )
    return resample(to_mono(data), rate, sr).astype(np.float32)


class StreamResampler:
    """Causal chunk-by-chunk resampler (soxr ResampleStream, HQ) for microphone audio.

    `process` accepts mono (n,) or multi-channel (n, channels) chunks of any length, mixes them
    to mono and returns the resampled samples available so far; `flush` returns the tail.
    """

    def __init__(self, in_rate: int, out_rate: int = MODEL_SR) -> None:
        if in_rate <= 0 or out_rate <= 0:
            raise GesturecastError(f"sample rates must be positive, got {in_rate} -> {out_rate}")
        self.in_rate = int(in_rate)
        self.out_rate = int(out_rate)
        self._stream = (
            None
            if self.in_rate == self.out_rate
            else soxr.ResampleStream(self.in_rate, self.out_rate, 1, dtype="float32", quality=RESAMPLE_QUALITY)
        )

    def process(self, chunk: np.ndarray) -> np.ndarray:
        """Resample one chunk; returns float32 mono output (possibly empty while soxr fills up)."""
        mono = to_mono(chunk).astype(np.float32)
        if self._stream is None:
            return mono
        return self._stream.resample_chunk(mono, last=False)

    def flush(self) -> np.ndarray:
        """Return the samples still held inside the resampler at the end of the stream."""
        if self._stream is None:
            return np.zeros(0, dtype=np.float32)
        return self._stream.resample_chunk(np.zeros(0, dtype=np.float32), last=True)

    def reset(self) -> None:
        """Forget all history, ready for a new stream at the same rates."""
        if self._stream is not None:
            self._stream.clear()

    @property
    def delay_samples(self) -> float:
        """Output samples currently held back by the resampler (its algorithmic latency)."""
        return 0.0 if self._stream is None else float(self._stream.delay())
