"""Causal speech features (80 log-mel bands + log energy) at 30 fps, identical offline and streaming.

Framing (docs/design.md, "Streaming contract"). Mel frame j (80 fps) is the Hann-windowed STFT of
samples [hop·j − n_fft, hop·j) with zeros before the signal's start, stamped at its window's end j·hop/sr.
Frame j = 0 is the all-zero window before the first sample. Offline this is librosa's
`center=False` STFT of the signal prefixed with n_fft zeros (numbering instead the frames t of the
signal prefixed with n_fft − hop = 600 zeros, mel frame t is j = t + 1: that prefix gives frames
j ≥ 1). Frame j needs samples < hop·j, so it is complete as soon as they arrive: no look-ahead.

Values. Power spectrum |STFT|² (one-sided, n_fft/2+1 bins, no normalisation); mel power through
librosa's Slaney-normalised filterbank (computed in mel.py, bit for bit librosa's); features = ln(mel power +
LOG_EPS) for the n_mels bands and ln(sum of the power spectrum + LOG_EPS) for the energy. LOG_EPS = 1e-10 is below
the 16-bit quantisation floor of a band (≈1e-9), so real recordings never reach it; digital silence maps to
ln(1e-10) ≈ −23.03.

30 fps. Pose frame k is stamped at k/fps and takes the features at that time, with mel frame j
stamped at j·hop/sr: the fractional mel index is u = k·sr/(hop·fps) (= 8k/3 at the defaults,
u = 8k/3 − 1 in that t numbering), linearly interpolated between frames ⌊u⌋ and ⌈u⌉
on the log features (weights 0, 2/3, 1/3 repeating every 3 pose frames). Pose frame k therefore
needs hop·⌈u⌉ samples: at most one hop beyond k/fps. Index and weights are exact integer
arithmetic, shared by both paths.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.loudness import TARGET_LUFS, CausalGain, apply_causal_gain, process_many
from gesturecast.model.features.mel import hann_window, mel_filterbank

#: Floor added before taking logs (see the module docstring).
LOG_EPS = 1e-10


@dataclass(frozen=True)
class SpeechFeatureConfig:
    """Parameters of the speech features (defaults are the paper's: docs/design.md, "The model")."""

    sr: int = 16000
    n_fft: int = 800
    hop: int = 200
    n_mels: int = 80
    fps: int = 30
    fmin: float = 0.0
    fmax: float = 8000.0
    causal_gain: bool = True
    target_lufs: float = TARGET_LUFS

    def __post_init__(self) -> None:
        if min(self.sr, self.n_fft, self.hop, self.n_mels, self.fps) <= 0:
            raise GesturecastError(f"speech feature sizes must be positive: {self}")
        if self.hop > self.n_fft:
            raise GesturecastError(f"hop ({self.hop}) must not exceed the window ({self.n_fft})")
        if not 0.0 <= self.fmin < self.fmax <= self.sr / 2:
            raise GesturecastError(f"need 0 <= fmin < fmax <= sr/2, got fmin={self.fmin}, fmax={self.fmax}")

    @property
    def n_features(self) -> int:
        """Values per frame: the mel bands plus the energy."""
        return self.n_mels + 1


@lru_cache(maxsize=8)
def _analysis(cfg: SpeechFeatureConfig) -> tuple[np.ndarray, np.ndarray]:
    """The Hann window and the feature matrix (n_mels + 1, n_fft/2+1), float64, computed once per config:
    the mel filterbank with a row of ones below it, so one product gives the bands and the total energy."""
    window = hann_window(cfg.n_fft)
    fb = mel_filterbank(cfg.sr, cfg.n_fft, cfg.n_mels, cfg.fmin, cfg.fmax)
    matrix = np.vstack([fb, np.ones((1, fb.shape[1]))])
    window.setflags(write=False)
    matrix.setflags(write=False)
    return window, matrix


def log_features(power: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Log-mel bands and log energy from power spectra (frames, bins) -> (frames, n_mels + 1), with
    `matrix` the feature matrix of `_analysis`."""
    return np.log(power @ matrix.T + LOG_EPS)


def pose_frame_index(k: np.ndarray | int, cfg: SpeechFeatureConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For pose frames k: the mel frames ⌊u⌋ and ⌈u⌉ around u = k·sr/(hop·fps), and the weight of ⌈u⌉."""
    k = np.asarray(k, dtype=np.int64)
    num, den = k * cfg.sr, cfg.hop * cfg.fps
    lo = num // den
    rem = num % den
    return lo, lo + (rem > 0), rem / den


def pose_frame_index_scalar(k: int, cfg: SpeechFeatureConfig) -> tuple[int, int, float]:
    """`pose_frame_index` for one frame in plain Python numbers (same arithmetic, no array overhead)."""
    lo, rem = divmod(k * cfg.sr, cfg.hop * cfg.fps)
    return lo, lo + (rem > 0), rem / (cfg.hop * cfg.fps)


def samples_needed(k: np.ndarray | int, cfg: SpeechFeatureConfig = SpeechFeatureConfig()) -> np.ndarray:
    """Number of audio samples pose frame k depends on (hop·⌈u⌉: at most one hop past k/fps)."""
    return pose_frame_index(k, cfg)[1] * cfg.hop


def num_frames(n_samples: int, cfg: SpeechFeatureConfig = SpeechFeatureConfig()) -> int:
    """Pose frames computable from n_samples of audio: all k with samples_needed(k) <= n_samples."""
    if n_samples < 0:
        raise GesturecastError(f"sample count must be non-negative, got {n_samples}")
    n_mel = n_samples // cfg.hop  # last complete mel frame
    return int(n_mel * cfg.hop * cfg.fps // cfg.sr) + 1


def frame_times(k: np.ndarray | int, cfg: SpeechFeatureConfig = SpeechFeatureConfig()) -> np.ndarray:
    """Timestamps (s) of pose frames k: the audio time k/fps they stand for, in both paths."""
    return np.asarray(k, dtype=np.float64) / cfg.fps


def mel_frames(x: np.ndarray, cfg: SpeechFeatureConfig = SpeechFeatureConfig()) -> np.ndarray:
    """Causal 80 fps features (frames j = 0 … N//hop, n_mels + 1) of already gain-adjusted audio.

    librosa `center=False` STFT of x prefixed with n_fft zeros: frame j ends at sample hop·j.
    """
    import librosa  # offline only: its STFT module is slow to import

    window, matrix = _analysis(cfg)
    padded = np.concatenate([np.zeros(cfg.n_fft), np.asarray(x, dtype=np.float64).reshape(-1)])
    stft = librosa.stft(padded, n_fft=cfg.n_fft, hop_length=cfg.hop, window=window, center=False)
    return log_features((np.abs(stft) ** 2).T, matrix)


def resample_to_fps(mel: np.ndarray, n_pose: int, cfg: SpeechFeatureConfig = SpeechFeatureConfig()) -> np.ndarray:
    """Linear interpolation of 80 fps log features at the pose-frame times k/fps, k < n_pose."""
    lo, hi, w = pose_frame_index(np.arange(n_pose), cfg)
    return (1.0 - w)[:, None] * mel[lo] + w[:, None] * mel[hi]


def speech_features(x: np.ndarray, cfg: SpeechFeatureConfig = SpeechFeatureConfig()) -> np.ndarray:
    """Offline features (K, n_mels + 1) float32 of 16 kHz mono audio, K = num_frames(len(x)).

    The causal gain (when enabled) is applied first, exactly as StreamingSpeechFeatures does.
    """
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    if not np.isfinite(x).all():
        raise GesturecastError("audio contains NaN or infinite samples")
    if cfg.causal_gain:
        x = apply_causal_gain(x, cfg.sr, cfg.target_lufs)
    return resample_to_fps(mel_frames(x, cfg), num_frames(x.shape[0], cfg), cfg).astype(np.float32)


class StreamingSpeechFeatures:
    """Streaming twin of `speech_features`: push audio in chunks of any size, get 30 fps frames.

    Memory is fixed: the last n_fft samples, the last mel frame and the gain state. Every mel frame a
    chunk completes is computed in one batch (one FFT call, one product with the feature matrix), also across
    streams (`push_many`).
    """

    def __init__(self, cfg: SpeechFeatureConfig = SpeechFeatureConfig()) -> None:
        self.cfg = cfg
        self._window, self._matrix = _analysis(cfg)
        self._gain = CausalGain(cfg.sr, cfg.target_lufs) if cfg.causal_gain else None
        self._history = np.zeros(cfg.n_fft)
        self._offsets = np.arange(cfg.n_fft)
        self._last_mel = np.zeros(cfg.n_features)
        self._zero_frame = log_features(np.zeros((1, cfg.n_fft // 2 + 1)), self._matrix)[0]
        self.reset()

    def reset(self) -> None:
        """Start a new stream: silence before it, no frames emitted."""
        if self._gain is not None:
            self._gain.reset()
        self._history[:] = 0.0
        self._since_hop = 0
        self._last_mel[:] = self._zero_frame
        self._n_mel = 1  # mel frame 0, the all-zero window, is complete before any sample
        self.frames_emitted = 0
        self._next = pose_frame_index_scalar(0, self.cfg)

    def _windows(self, x: np.ndarray) -> np.ndarray:
        """The middle of `push`: the Hann-windowed frames (k, n_fft) of the k mel frames that the gained samples x
        complete, oldest first; keeps the history."""
        n_fft, hop = self.cfg.n_fft, self.cfg.hop
        signal = np.concatenate([self._history, x])
        ends = np.arange(n_fft + hop - self._since_hop, signal.shape[0] + 1, hop)
        self._history[:] = signal[-n_fft:]
        self._since_hop = (self._since_hop + x.shape[0]) % hop
        return signal[(ends - n_fft)[:, None] + self._offsets] * self._window

    def _emit(self, new: np.ndarray) -> np.ndarray:
        """The second half of `push`: the 30 fps frames (n_new, n_features) that the new mel frames complete."""
        # mel frames first_mel-1 (the last one before this chunk), first_mel, ... as rows of `mel`
        first_mel = self._n_mel
        mel = np.concatenate([self._last_mel[None], new]) if new.shape[0] else self._last_mel[None]
        self._n_mel += new.shape[0]
        out = []
        while self._next[1] <= self._n_mel - 1:
            lo, hi, w = self._next
            # pose frames are emitted as soon as their last mel frame completes, so lo >= first_mel - 1
            out.append((1.0 - w) * mel[lo - first_mel + 1] + w * mel[hi - first_mel + 1])
            self.frames_emitted += 1
            self._next = pose_frame_index_scalar(self.frames_emitted, self.cfg)
        self._last_mel[:] = mel[-1]
        return np.asarray(out, dtype=np.float32).reshape(len(out), self.cfg.n_features)

    def push(self, chunk: np.ndarray) -> np.ndarray:
        """Feed mono 16 kHz samples (any length, also 0 or 1); returns the new 30 fps frames (n_new, 81)."""
        return push_many([self], [chunk])[0]


def push_many(streams: list[StreamingSpeechFeatures], chunks: list[np.ndarray]) -> list[np.ndarray]:
    """`push` of one chunk into each of several streams of one config, with one FFT and one product with the
    feature matrix for all of them, and one K-weighting filter call for chunks of equal length (many avatars in
    one process: per-call overhead, not arithmetic, is what a frame's few mel frames per stream cost). Returns
    each stream's new frames, as its own `push` would."""
    if not streams:
        return []
    cfg = streams[0].cfg
    if any(stream.cfg != cfg for stream in streams):
        raise GesturecastError("push_many needs streams of one speech-feature config")
    xs = []
    for chunk in chunks:
        x = np.asarray(chunk, dtype=np.float64).reshape(-1)
        if not np.isfinite(x).all():
            raise GesturecastError("audio contains NaN or infinite samples")
        xs.append(x)
    if len(xs) != len(streams):
        raise GesturecastError(f"push_many got {len(xs)} chunks for {len(streams)} streams")
    if cfg.causal_gain:
        xs = process_many([stream._gain for stream in streams], xs)
    windows = [stream._windows(x) for stream, x in zip(streams, xs)]
    spectrum = np.fft.rfft(windows[0] if len(windows) == 1 else np.concatenate(windows), axis=-1)
    mel = log_features(spectrum.real**2 + spectrum.imag**2, streams[0]._matrix)
    return [stream._emit(new) for stream, new in zip(streams, split_rows(mel, [w.shape[0] for w in windows]))]


def split_rows(rows: np.ndarray, counts: list[int]) -> list[np.ndarray]:
    """`rows` cut into consecutive pieces of `counts` rows (np.split's own work costs more than one stream's frame)."""
    if len(counts) == 1:
        return [rows]
    return np.split(rows, np.cumsum(counts)[:-1].tolist())
