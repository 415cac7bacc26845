"""load_audio reads every common WAV/FLAC layout as 16 kHz mono and names the file on bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
import soxr

from gesturecast.model.core.errors import InputFileError
from gesturecast.model.features.audio_io import MODEL_SR, StreamResampler, load_audio


def _tone(sr: int, seconds: float = 0.5, freq: float = 440.0, amp: float = 0.5) -> np.ndarray:
    """A sine test tone."""
    t = np.arange(int(sr * seconds)) / sr
    return amp * np.sin(2 * np.pi * freq * t)


# (container, subtype, worst quantisation error of a 0.5-amplitude tone)
_LAYOUTS = [
    ("WAV", "PCM_U8", 1 / 64),
    ("WAV", "PCM_16", 1e-4),
    ("WAV", "PCM_24", 1e-6),
    ("WAV", "PCM_32", 1e-8),
    ("WAV", "FLOAT", 1e-7),
    ("WAV", "DOUBLE", 1e-7),
    ("FLAC", "PCM_S8", 1 / 64),
    ("FLAC", "PCM_16", 1e-4),
    ("FLAC", "PCM_24", 1e-6),
]


@pytest.mark.parametrize(("container", "subtype", "tol"), _LAYOUTS)
def test_bit_depths_read_as_float32(tmp_path: Path, container: str, subtype: str, tol: float) -> None:
    x = _tone(MODEL_SR)
    path = tmp_path / f"tone_{subtype}.{container.lower()}"
    sf.write(path, x, MODEL_SR, subtype=subtype, format=container)
    y = load_audio(path)
    assert y.dtype == np.float32 and y.shape == x.shape
    np.testing.assert_allclose(y, x, atol=tol)


def test_six_channels_are_averaged(tmp_path: Path) -> None:
    x = _tone(MODEL_SR)
    weights = np.array([1.0, 0.5, 0.0, -0.25, 0.75, 0.2])
    path = tmp_path / "six.wav"
    sf.write(path, x[:, None] * weights[None, :] * 0.9, MODEL_SR, subtype="FLOAT")
    np.testing.assert_allclose(load_audio(path), x * 0.9 * weights.mean(), atol=1e-6)


@pytest.mark.parametrize("sr", [8000, 22050, 44100, 48000, 96000])
def test_other_rates_resampled_to_16k(tmp_path: Path, sr: int) -> None:
    path = tmp_path / f"tone_{sr}.wav"
    sf.write(path, _tone(sr, seconds=1.0, freq=1000.0), sr, subtype="FLOAT")
    y = load_audio(path)
    assert y.shape == (MODEL_SR,)
    middle = slice(1000, MODEL_SR - 1000)  # away from the resampler's edge transients
    np.testing.assert_allclose(y[middle], _tone(MODEL_SR, seconds=1.0, freq=1000.0)[middle], atol=2e-3)


def test_real_recording(data_dir: Path) -> None:
    y = load_audio(data_dir / "speech" / "arctic_a0007.wav")
    assert y.dtype == np.float32 and y.shape == (64000,)
    assert 0.1 < np.abs(y).max() <= 1.0


def _write_broken(tmp_path: Path, kind: str) -> Path:
    """A file of one broken kind."""
    path = tmp_path / f"{kind}.wav"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "no_samples":
        sf.write(path, np.zeros(0), MODEL_SR)
    elif kind == "not_audio":
        path.write_text("this is a transcript, not a recording\n" * 20)
    elif kind == "truncated_header":
        good = tmp_path / "good.wav"
        sf.write(good, _tone(MODEL_SR), MODEL_SR)
        path.write_bytes(good.read_bytes()[:30])
    elif kind in ("nan", "inf"):
        x = _tone(MODEL_SR)
        x[100] = np.nan if kind == "nan" else np.inf
        sf.write(path, x, MODEL_SR, subtype="FLOAT")
    elif kind == "too_low_rate":
        sf.write(path, _tone(4000), 4000)
    elif kind == "directory":
        path.mkdir()
    return path


@pytest.mark.parametrize(
    ("kind", "words"),
    [
        ("missing", "no such file"),
        ("empty", "empty"),
        ("no_samples", "no audio samples"),
        ("not_audio", "not a readable audio file"),
        ("truncated_header", "not a readable audio file"),
        ("nan", "NaN"),
        ("inf", "infinite"),
        ("too_low_rate", "below the supported minimum"),
        ("directory", "directory"),
    ],
)
def test_bad_files_raise_input_file_error(tmp_path: Path, kind: str, words: str) -> None:
    path = tmp_path / "missing.wav" if kind == "missing" else _write_broken(tmp_path, kind)
    with pytest.raises(InputFileError) as info:
        load_audio(path)
    assert str(info.value).startswith(f"{path}: ")
    assert words in str(info.value)


def test_stream_resampler_matches_whole_file_resampling() -> None:
    rng = np.random.default_rng(1)
    x = rng.standard_normal(48000).astype(np.float32) * 0.1
    stereo = np.stack([x, 0.5 * x], axis=1)
    rs = StreamResampler(48000)
    sizes = rng.integers(1, 2000, size=200)
    edges = np.concatenate([[0], np.cumsum(sizes)])
    edges = edges[edges < len(x)]
    pieces = [rs.process(stereo[a:b]) for a, b in zip(edges, list(edges[1:]) + [len(x)])]
    out = np.concatenate(pieces + [rs.flush()])
    whole = soxr.resample(0.75 * x, 48000, MODEL_SR, quality="HQ")
    assert out.shape == whole.shape
    np.testing.assert_allclose(out, whole, atol=1e-6)


def test_stream_resampler_same_rate_passes_through() -> None:
    rs = StreamResampler(MODEL_SR)
    x = np.arange(10, dtype=np.float32)
    np.testing.assert_array_equal(rs.process(x), x)
    assert rs.flush().shape == (0,)
