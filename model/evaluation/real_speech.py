"""The real-speech check: real recordings joined with noise-filled pauses, generated through the streaming path,
and the hands' mean speed while speaking compared with that in the pauses."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gesturecast.model.core.errors import InputFileError
from gesturecast.model.evaluation.decoding import hand_indices, root_positions
from gesturecast.model.evaluation.metrics import joint_speed
from gesturecast.model.evaluation.targets import TARGET_REAL_SPEECH
from gesturecast.model.features.audio_io import MODEL_SR, load_audio
from gesturecast.model.inference.generate import generate_features
from gesturecast.model.inference.pretrained import PretrainedModel

REAL_SPEECH_GAP_S = 2.0


def _noise_floor(audio: np.ndarray, sr: int) -> float:
    """RMS of the quietest tenth of a clip's 25 ms frames (its recording's noise floor)."""
    win = int(0.025 * sr)
    frames = np.lib.stride_tricks.sliding_window_view(audio[: len(audio) // win * win], win)[::win]
    rms = np.sqrt(np.mean(frames.astype(np.float64) ** 2, axis=1))
    return float(np.percentile(rms, 10)) if rms.size else 0.0


def real_speech_signal(
    clips: Sequence[np.ndarray], gap_s: float = REAL_SPEECH_GAP_S, sr: int = MODEL_SR, seed: int = 0
) -> tuple[np.ndarray, list[tuple[float, float]]]:
    """The clips joined with `gap_s` pauses before, between and after them, the pauses filled with white noise at
    the quietest clip's noise floor; returns the signal and the (start, end) seconds of each clip."""
    rng = np.random.default_rng(seed)
    level = min(_noise_floor(c, sr) for c in clips)
    gap = int(round(gap_s * sr))
    parts, spans, cursor = [], [], 0
    for clip in clips:
        parts.append(rng.normal(0.0, level, gap))
        cursor += gap
        parts.append(np.asarray(clip, dtype=np.float64))
        spans.append((cursor / sr, (cursor + len(clip)) / sr))
        cursor += len(clip)
    parts.append(rng.normal(0.0, level, gap))
    return np.concatenate(parts).astype(np.float32), spans


def speaking_mask(spans: Sequence[tuple[float, float]], count: int, fps: float) -> np.ndarray:
    """Which of `count` hand-speed samples (the speed between frames k and k+1, at (k+0.5)/fps) fall in speech."""
    times = (np.arange(count) + 0.5) / fps
    return np.any([(times >= a) & (times < b) for a, b in spans], axis=0)


def real_speech_check(model: PretrainedModel, wav_dir: str | Path, embeddings: dict[str, np.ndarray]) -> dict[str, Any]:
    """Mean hand speed while speaking vs in the pauses, generating from the WAVs of `wav_dir` (real speech) joined
    with pauses (`real_speech_signal`), through the same causal path as streaming, for each style."""
    wav_dir = Path(wav_dir)
    paths = sorted(wav_dir.glob("*.wav"))
    if not paths:
        raise InputFileError(wav_dir, "no .wav files for the real-speech check")
    signal, spans = real_speech_signal([load_audio(p) for p in paths])
    hands = hand_indices(model)
    per_style, speaking, silent = {}, [], []
    for name, embedding in embeddings.items():
        speed = joint_speed(root_positions(model, generate_features(model, signal, embedding))[:, hands], model.fps)
        speed = speed.mean(axis=1)
        mask = speaking_mask(spans, len(speed), model.fps)
        speaking.append(speed[mask])
        silent.append(speed[~mask])
        per_style[name] = float(speed[mask].mean() / max(speed[~mask].mean(), 1e-9))
    ratio = float(np.concatenate(speaking).mean() / max(np.concatenate(silent).mean(), 1e-9))
    return {
        "files": [p.name for p in paths],
        "gap_s": REAL_SPEECH_GAP_S,
        "speaking_speed": float(np.concatenate(speaking).mean()),
        "silence_speed": float(np.concatenate(silent).mean()),
        "ratio": ratio,
        "per_style_ratio": per_style,
        "passed": ratio >= TARGET_REAL_SPEECH,
    }
