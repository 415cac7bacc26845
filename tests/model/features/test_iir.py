"""The numpy IIR filter of the loudness gain against scipy's lfilter, and the K-weighting biquads against
pyloudnorm's (both imported here only, as references)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
from pyloudnorm.iirfilter import IIRfilter

from gesturecast.model.features.iir import BLOCK, BlockIIR, rbj_biquad
from gesturecast.model.features.loudness import k_weighting_filters

SR = 16000


def _k_weighting() -> tuple[np.ndarray, np.ndarray]:
    (b1, a1), (b2, a2) = k_weighting_filters(SR)
    return np.convolve(b1, b2), np.convolve(a1, a2)


@pytest.mark.parametrize("sr", [16000, 22050, 48000])
def test_the_biquads_are_pyloudnorms(sr: int) -> None:
    for kind, gain, q, fc in (("high_shelf", 4.0, 1.0 / np.sqrt(2.0), 1500.0), ("high_pass", 0.0, 0.5, 38.0)):
        reference = IIRfilter(gain, q, fc, sr, kind)
        b, a = rbj_biquad(kind, gain, q, fc, sr)
        np.testing.assert_allclose(b, reference.b, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(a, reference.a, rtol=1e-14, atol=1e-15)
    with pytest.raises(ValueError, match="unknown biquad"):
        rbj_biquad("low_shelf", 1.0, 1.0, 100.0, sr)


@pytest.mark.parametrize("piece", [1, 63, 64, 1600, 2205])
def test_the_filter_is_lfilter_for_any_piece_length(piece: int) -> None:
    rng = np.random.default_rng(piece)
    x = rng.standard_normal(3 * SR)
    zi = rng.standard_normal(4)
    b, a = _k_weighting()
    want, want_state = scipy.signal.lfilter(b, a, x, zi=zi)
    got, state = BlockIIR(b, a, piece).filter(x, zi)
    scale = np.abs(want).max()
    assert np.abs(got - want).max() < 1e-8 * scale
    assert np.abs(state - want_state).max() < 1e-8 * scale
    assert np.abs(got - x).max() > 0.1 * scale  # the filter did something


def test_a_resonant_filter_also_matches() -> None:
    b, a = scipy.signal.iirpeak(1000.0, 5.0, SR)  # poles close to the unit circle, a 2nd order
    x = np.random.default_rng(1).standard_normal(SR)
    want, _ = scipy.signal.lfilter(b, a, x, zi=np.zeros(2))
    got, _ = BlockIIR(b, a, 1600).filter(x, np.zeros(2))
    assert np.abs(got - want).max() < 1e-8 * np.abs(want).max()


def test_piece_by_piece_and_row_by_row_give_the_same_bits() -> None:
    rng = np.random.default_rng(2)
    b, a = _k_weighting()
    iir = BlockIIR(b, a, 1600)
    x, zi = rng.standard_normal((5, 4 * 1600)), rng.standard_normal((5, 4))
    whole, whole_state = iir.filter(x, zi)
    for row in range(5):
        state, parts = zi[row], []
        for start in range(0, x.shape[1], 1600):
            part, state = iir.filter(x[row, start : start + 1600], state)
            parts.append(part)
        np.testing.assert_array_equal(np.concatenate(parts), whole[row])
        np.testing.assert_array_equal(state, whole_state[row])


def test_short_and_empty_input_and_bad_filters() -> None:
    b, a = _k_weighting()
    iir = BlockIIR(b, a, 1600)
    zi = np.random.default_rng(3).standard_normal(4)
    out, state = iir.filter(np.zeros(0), zi)
    assert out.shape == (0,)
    np.testing.assert_array_equal(state, zi)
    x = np.random.default_rng(4).standard_normal(BLOCK + 5)
    want, want_state = scipy.signal.lfilter(b, a, x, zi=zi)
    got, got_state = iir.filter(x, zi)
    np.testing.assert_allclose(got, want, atol=1e-9)
    np.testing.assert_allclose(got_state, want_state, atol=1e-9)
    with pytest.raises(ValueError):
        BlockIIR(b, a * 2.0, 1600)
    with pytest.raises(ValueError):
        BlockIIR(b, a, 0)
