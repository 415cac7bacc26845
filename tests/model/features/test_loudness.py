"""Loudness: offline −20 LUFS normalisation and the causal gain rule shared by offline and live paths."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyloudnorm
import pytest
import scipy.signal

from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.features.loudness import (
    GAIN_MIN_DB,
    CausalGain,
    apply_causal_gain,
    integrated_loudness,
    k_weighting_filters,
    mean_square_to_lufs,
    normalize_loudness,
    process_many,
)
from helpers.chunks import next_chunks
from helpers.data import real_speech

SR = 16000


@pytest.fixture(scope="module")
def speech_20s() -> np.ndarray:
    """20 s of real speech: 2.4 s of digital silence, then the ARCTIC sentences in turn with pauses."""
    return real_speech(20.0, lead=2.4).astype(np.float64)


def _at_lufs(x: np.ndarray, lufs: float) -> np.ndarray:
    """x scaled to an integrated loudness, without any peak limit."""
    return x * 10.0 ** ((lufs - integrated_loudness(x, SR)) / 20.0)


def _speechlike(x: np.ndarray, on_s: float = 0.3, off_s: float = 0.1) -> np.ndarray:
    """x with block-aligned gaps 40 dB down (on_s loud, off_s quiet): steady noise is not speech to the gain's
    noise gate, noise with gaps between its "words" is."""
    period = int(round((on_s + off_s) * SR))
    on = (np.arange(len(x)) % period) < int(round(on_s * SR))
    return x * np.where(on, 1.0, 0.01)


def _chunked(gain: CausalGain, x: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Feed x through `gain` in chunks of the given sizes (cycled) and join the output."""
    out, i, n = [], 0, 0
    while i < len(x):
        size = int(sizes[n % len(sizes)])
        out.append(gain.process(x[i : i + size]))
        i, n = i + size, n + 1
    return np.concatenate(out)


def test_process_many_equals_separate_gains_with_empty_and_equal_chunks(speech_20s: np.ndarray) -> None:
    """Four streams, two of them completing their blocks in the same calls (one filter call over their rows), one
    fed nothing every other call."""
    clips = [speech_20s, speech_20s[::-1].copy(), speech_20s * 0.1, speech_20s[SR:]]
    sizes = [[533], [533], [0, 1600], [160, 4096]]
    together, alone = [CausalGain(SR) for _ in clips], [CausalGain(SR) for _ in clips]
    got: list[list[np.ndarray]] = [[] for _ in clips]
    want: list[list[np.ndarray]] = [[] for _ in clips]
    starts = [0] * len(clips)
    for call in range(150):
        chunks = next_chunks(clips, sizes, starts, call)
        for k, out in enumerate(process_many(together, chunks)):
            got[k].append(out)
            want[k].append(alone[k].process(chunks[k]))
    for k in range(len(clips)):
        np.testing.assert_array_equal(np.concatenate(got[k]), np.concatenate(want[k]))
        assert together[k].gain_db == alone[k].gain_db
    assert together[0].gain_db != 0.0  # the gain moved: 5 s, the speech starting after 2.4 s of silence


def test_k_weighting_matches_pyloudnorm() -> None:
    noise = np.random.default_rng(0).standard_normal(5 * SR) * 0.05
    weighted = noise
    for b, a in k_weighting_filters(SR):
        weighted = scipy.signal.lfilter(b, a, weighted)
    ours = mean_square_to_lufs(float(np.mean(weighted[SR:] ** 2)))
    assert ours == pytest.approx(pyloudnorm.Meter(SR).integrated_loudness(noise[SR:]), abs=0.05)


@pytest.mark.parametrize("name", ["arctic_a0007", "arctic_a0009", "both with pauses"])
def test_normalize_loudness_reaches_minus_20(data_dir: Path, name: str) -> None:
    x = load_audio(data_dir / "speech" / f"{name}.wav") if name.startswith("arctic") else real_speech(60.0, lead=2.4)
    for scale in (0.05, 1.0):
        y = normalize_loudness(x * scale, SR)
        assert y.dtype == np.float32
        assert pyloudnorm.Meter(SR).integrated_loudness(y.astype(np.float64)) == pytest.approx(-20.0, abs=0.5)


def test_normalize_loudness_silence_and_peak_limit() -> None:
    silent = np.zeros(SR, dtype=np.float32)
    np.testing.assert_array_equal(normalize_loudness(silent, SR), silent)
    spiky = np.random.default_rng(0).standard_normal(2 * SR) * 1e-3
    spiky[::4000] = 0.5  # clicks: at −20 LUFS their peaks would be far above 1
    y = normalize_loudness(spiky, SR)
    assert np.abs(y).max() == pytest.approx(1.0)
    assert integrated_loudness(y, SR) < -20.0


def test_causal_gain_is_chunking_invariant(speech_20s: np.ndarray) -> None:
    x = speech_20s[: 8 * SR]
    whole = apply_causal_gain(x, SR)
    rng = np.random.default_rng(3)
    for sizes in ([1] * 50 + [1600, 3, 4096], rng.integers(1, 5000, size=97), [160], [533]):
        np.testing.assert_array_equal(_chunked(CausalGain(SR), x, np.asarray(sizes)), whole)
    assert not np.allclose(whole, x)  # the gain did something, so equality above is not trivial


def test_quiet_and_loud_speech_meet_after_3_s(speech_20s: np.ndarray) -> None:
    onset = int(np.argmax(np.abs(speech_20s) > 1e-3))
    quiet = apply_causal_gain(_at_lufs(speech_20s, -40.0), SR)[onset + 3 * SR :]
    loud = apply_causal_gain(_at_lufs(speech_20s, -12.0), SR)[onset + 3 * SR :]
    lq, ll = integrated_loudness(quiet, SR), integrated_loudness(loud, SR)
    assert abs(lq - ll) < 2.0, (lq, ll)
    assert abs(lq + 20.0) < 2.5 and abs(ll + 20.0) < 2.5, (lq, ll)


def test_causal_gain_is_causal(speech_20s: np.ndarray) -> None:
    x = speech_20s[: 8 * SR]
    cut = 5 * SR + 777  # inside a gain block
    y = x.copy()
    y[cut:] *= 4.0
    a, b = apply_causal_gain(x, SR), apply_causal_gain(y, SR)
    np.testing.assert_array_equal(a[:cut], b[:cut])
    assert not np.allclose(a[cut:] * 4.0, b[cut:])  # the louder tail did change the gain later on


@pytest.mark.parametrize(("lufs", "expected_db"), [(-35.0, 15.0), (-20.0, 0.0), (0.0, GAIN_MIN_DB)])
def test_speechlike_input_settles_at_bounded_target(lufs: float, expected_db: float) -> None:
    noise = _speechlike(_at_lufs(np.random.default_rng(5).standard_normal(6 * SR), lufs))
    gain = CausalGain(SR)
    gain.process(noise)
    assert gain.gain_db == pytest.approx(expected_db, abs=0.5)


@pytest.mark.parametrize("lufs", [-45.0, -30.0])
def test_steady_noise_is_not_gained_up_and_speech_after_it_is(speech_20s: np.ndarray, lufs: float) -> None:
    onset = int(np.argmax(np.abs(speech_20s) > 1e-3))
    speech = _at_lufs(speech_20s[onset:], lufs + 15.0)
    fan = _at_lufs(np.random.default_rng(6).standard_normal(10 * SR + len(speech)), lufs)  # above the speech gate
    gain = CausalGain(SR)
    gain.process(fan[: 10 * SR])
    assert gain.gain_db == 0.0
    gain.process(fan[10 * SR :] + speech)  # the fan goes on under the speech
    assert gain.gain_db == pytest.approx(-20.0 - (lufs + 15.0), abs=2.5)


def test_silence_keeps_unity_gain() -> None:
    gain = CausalGain(SR)
    np.testing.assert_array_equal(gain.process(np.zeros(3 * SR)), np.zeros(3 * SR))
    assert gain.gain_db == 0.0
    gain.process(np.random.default_rng(0).standard_normal(SR) * 1e-5)  # below the speech gate
    assert gain.gain_db == 0.0


def test_gain_ramps_without_clicks_and_attacks_fast() -> None:
    base = np.random.default_rng(8).standard_normal(8 * SR)
    x = _speechlike(_at_lufs(base, -30.0))
    x[4 * SR :] *= 10.0  # +20 dB at 4 s: the gain must come down
    y = CausalGain(SR).process(x)
    g = y / x
    assert np.abs(np.diff(g)).max() < 0.01  # ramped inside blocks: no steps, no clicks
    g_db = 20 * np.log10(g)
    before = g_db[4 * SR - 1]
    assert before == pytest.approx(10.0, abs=0.5)
    # the 3 s power average rises fast (measured: 14.2 dB taken back after 1 s, 16.8 dB after 2 s)
    assert before - g_db[5 * SR] > 12.0 and before - g_db[6 * SR] > 15.5
    # from the block after the step (its gain was fixed before the step), down monotonically
    assert np.all(np.diff(g_db[4 * SR + SR // 10 : 6 * SR]) <= 0.0)
