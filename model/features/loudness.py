"""Loudness normalisation towards −20 LUFS: offline (whole file) and one causal gain rule for live use.

The causal rule (`CausalGain`) is what the speech features use both offline and live, so that a
model trained on whole files sees exactly the gain it will see from a microphone. Whole-file
integrated loudness (`normalize_loudness`) is only for data preparation and inspection.

Causal rule, per block of BLOCK_S seconds (1600 samples at 16 kHz):
  1. K-weight each block once it is complete (ITU-R BS.1770 stage 1 high shelf + stage 2 high pass,
     pyloudnorm's filter definitions, as one 4th-order filter carrying its state from block to block:
     `iir.BlockIIR`, numpy only). A block is filtered whole whatever the chunks it arrived in, so any
     chunking gives the same bits.
  2. Block mean square z_n of the K-weighted block; block loudness −0.691 + 10·log10(z_n).
  3. A noise gate, then BS.1770's two gates run as running averages. The noise gate: a block counts
     only if it is at least NOISE_GATE_LU above the noise floor, the quietest block of the last
     NOISE_WINDOW_S seconds (itself included); steady noise never is, so a stream that opens on a fan
     or a room's hum is not gained up to speech level (it was, +30 dB, before this gate). Within 3 s
     of digital silence the floor is −inf and only the absolute gate applies. Blocks passing the
     noise gate and at or above SPEECH_GATE_LUFS update a running mean square m_abs; those also
     above (loudness of m_abs) + REL_GATE_LU update m_rel, the speech-only estimate (pauses and
     breaths excluded, as integrated loudness excludes them). Silence updates neither, so it holds
     the gain. Each average gives its newest block the weight a = max(1/count, BLOCK_S / tau): a
     plain mean at first, then an exponential average
     with tau = GATE_TAU_S (m_abs) or ESTIMATE_TAU_S (m_rel, ≈3 s). m_abs always tracks, so the
     relative gate follows a speaker who gets quieter and cannot lock up. Being power averages,
     both rise fast when the level rises (14 dB of a +20 dB step within 1 s) and fall slowly when
     it drops (a sustained −20 dB drop is only partly followed after 20 s).
  4. Target gain T = target − (−0.691 + 10·log10 m_rel), clipped to [GAIN_MIN_DB, GAIN_MAX_DB];
     it changes only on speech blocks and is held through pauses and silence.
  5. Smoothed gain G in dB, starting at 0 dB and held there until the first speech block, steps
     towards T by a one-pole rule every block: fast (ATTACK_TAU_S) when the gain must drop,
     slower (RELEASE_TAU_S) when it may rise.
  6. The gain decided after block n is applied inside block n+1, ramped linearly from the value
     reached at the end of block n to 10^(G_n/20) at the last sample of block n+1 (no clicks).
Block n's gain therefore depends only on blocks < n: it can be applied the moment a sample
arrives, with no latency. The output is not clipped (the features take logs; clipping would
only distort them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.iir import BlockIIR, rbj_biquad

#: Loudness the gain rules aim for (the paper's −20 LUFS: docs/design.md, "The model").
TARGET_LUFS = -20.0
#: Gain block length: the gain changes once per block (ramped linearly inside it).
BLOCK_S = 0.1
#: Time constant of the running loudness estimate (exponential average over ≈3 s of speech).
ESTIMATE_TAU_S = 3.0
#: Bounds of the causal gain: at most 10 dB of attenuation and 30 dB of amplification.
GAIN_MIN_DB = -10.0
GAIN_MAX_DB = 30.0
#: Absolute gate: blocks quieter than this do not update the estimate. BS.1770 uses −70 LUFS, but
#: a microphone's noise floor before the first word (−52…−59 LUFS in the ARCTIC clips) would then
#: drive the gain to +30 dB and the first word would arrive ≈25 dB too loud. The gate is therefore
#: TARGET_LUFS − GAIN_MAX_DB: a block that even the largest gain cannot lift to the target is not
#: treated as speech.
SPEECH_GATE_LUFS = TARGET_LUFS - GAIN_MAX_DB
#: Noise gate: a block must be this far above the quietest block of the last NOISE_WINDOW_S seconds. Speech has
#: gaps between words 15-30 dB below it within any few seconds; steady noise varies by a dB or two.
NOISE_GATE_LU = 10.0
NOISE_WINDOW_S = 3.0
#: Time constant of the absolute-gated average that sets the relative gate: shorter than the
#: estimate's, so that after the speaker gets quieter the gate follows within ≈2 s.
GATE_TAU_S = 1.0
#: BS.1770 relative gate: blocks this far below the running absolute-gated loudness are pauses.
REL_GATE_LU = -10.0
#: Gain smoothing: a fast attack when the gain must fall, a slow release when it may rise.
ATTACK_TAU_S = 0.1
RELEASE_TAU_S = 0.5
#: BS.1770 offset between K-weighted mean square (dB) and loudness (LUFS).
LOUDNESS_OFFSET_DB = -0.691
#: Offline normalisation keeps the peak magnitude at or below this value.
PEAK_CEILING = 1.0
#: BS.1770 gating block used by pyloudnorm's integrated loudness.
INTEGRATION_BLOCK_S = 0.4


def k_weighting_filters(sr: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """The two BS.1770 K-weighting biquads (b, a) at `sr` Hz, as pyloudnorm's meter defines them."""
    return [rbj_biquad("high_shelf", 4.0, 1.0 / np.sqrt(2.0), 1500.0, sr), rbj_biquad("high_pass", 0.0, 0.5, 38.0, sr)]


def mean_square_to_lufs(mean_square: float) -> float:
    """Loudness in LUFS of a K-weighted mono mean square (−inf for zero)."""
    if mean_square <= 0.0:
        return float("-inf")
    return LOUDNESS_OFFSET_DB + 10.0 * float(np.log10(mean_square))


def one_pole_coefficient(step_s: float, tau_s: float) -> float:
    """Fraction of the remaining gap a one-pole smoother closes in one step of `step_s` seconds."""
    return 1.0 - float(np.exp(-step_s / tau_s))


def integrated_loudness(x: np.ndarray, sr: int) -> float:
    """BS.1770 integrated loudness (pyloudnorm, imported here: offline only); signals shorter than 400 ms are
    measured as one block."""
    import pyloudnorm

    x = np.asarray(x, dtype=np.float64)
    if x.shape[0] == 0:
        return float("-inf")
    block_s = min(INTEGRATION_BLOCK_S, x.shape[0] / sr)
    return float(pyloudnorm.Meter(sr, block_size=block_s).integrated_loudness(x))


def normalize_loudness(x: np.ndarray, sr: int, target_lufs: float = TARGET_LUFS) -> np.ndarray:
    """Scale a whole signal to `target_lufs` integrated loudness (offline; needs the whole file).

    Silent input is returned unchanged. If the scaled peak would exceed PEAK_CEILING the whole
    signal is scaled down to that peak instead, so the result ends quieter than the target.
    """
    x = np.asarray(x)
    out_dtype = x.dtype if np.issubdtype(x.dtype, np.floating) else np.float64
    loudness = integrated_loudness(x, sr)
    if not np.isfinite(loudness):
        return x.astype(out_dtype, copy=True)
    y = x.astype(np.float64) * 10.0 ** ((target_lufs - loudness) / 20.0)
    peak = float(np.max(np.abs(y)))
    if peak > PEAK_CEILING:
        y *= PEAK_CEILING / peak
    return y.astype(out_dtype)


@dataclass
class CausalGainState:
    """Everything `CausalGain` remembers between chunks (fixed size, whatever the stream length)."""

    zi: np.ndarray  # the K-weighting filter's state at the start of the current block
    block: np.ndarray  # the current block's input samples so far
    recent: np.ndarray  # block loudness (LUFS) of the last NOISE_WINDOW_S seconds, a ring; +inf when unfilled
    pos: int = 0
    n_blocks: int = 0
    n_abs: int = 0
    mean_square_abs: float = 0.0
    n_rel: int = 0
    mean_square_rel: float = 0.0
    target_db: float = 0.0
    gain_db: float = 0.0
    gain_start: float = 1.0
    gain_end: float = 1.0


class CausalGain:
    """Causal automatic gain towards `target_lufs`; same output for any chunking of the input."""

    def __init__(self, sr: int, target_lufs: float = TARGET_LUFS) -> None:
        if sr <= 0:
            raise GesturecastError(f"sample rate must be positive, got {sr}")
        self.sr = int(sr)
        self.target_lufs = float(target_lufs)
        self.block_len = max(1, int(round(BLOCK_S * sr)))
        block_s = self.block_len / self.sr
        (b1, a1), (b2, a2) = k_weighting_filters(self.sr)
        # the two biquads as one 4th-order filter, one call per block (it differs from the cascade by ~1e-12
        # relative, far below what a loudness estimate can notice)
        self._filter = BlockIIR(np.convolve(b1, b2), np.convolve(a1, a2), self.block_len)
        self._ramp = np.arange(1, self.block_len + 1, dtype=np.float64) / self.block_len
        self._estimate_weight = block_s / ESTIMATE_TAU_S
        self._gate_weight = block_s / GATE_TAU_S
        self._attack = one_pole_coefficient(block_s, ATTACK_TAU_S)
        self._release = one_pole_coefficient(block_s, RELEASE_TAU_S)
        self._window_blocks = max(1, int(round(NOISE_WINDOW_S / block_s)))
        self.state = self._initial_state()

    def _initial_state(self) -> CausalGainState:
        """Silence before the stream: zero filter memory, empty block, unity gain."""
        return CausalGainState(
            zi=np.zeros(self._filter.order),
            block=np.zeros(self.block_len),
            recent=np.full(self._window_blocks, np.inf),
        )

    def reset(self) -> None:
        """Forget all history, as at construction."""
        self.state = self._initial_state()

    @property
    def gain_db(self) -> float:
        """The smoothed gain (dB) that will be reached at the end of the current block."""
        return self.state.gain_db

    def _smoothed_gain_db(self) -> float:
        """One block's step of the smoothed gain towards the target: fast attack, slower release."""
        st = self.state
        coefficient = self._attack if st.target_db < st.gain_db else self._release
        return st.gain_db + coefficient * (st.target_db - st.gain_db)

    @staticmethod
    def _weight(count: int, steady_weight: float) -> float:
        """Running-average weight of the newest block: a plain mean at first, then exponential."""
        return max(1.0 / count, steady_weight)

    def _finish_block(self, block_ms: float) -> None:
        """Update the loudness estimate and the gain ramp for the next block from the completed one's K-weighted
        mean square."""
        st = self.state
        block_lufs = mean_square_to_lufs(block_ms)
        st.recent[st.n_blocks % self._window_blocks] = block_lufs
        st.n_blocks += 1
        above_noise = block_lufs >= float(st.recent.min()) + NOISE_GATE_LU
        if above_noise and block_lufs >= SPEECH_GATE_LUFS:
            st.n_abs += 1
            st.mean_square_abs += self._weight(st.n_abs, self._gate_weight) * (block_ms - st.mean_square_abs)
            if block_lufs >= mean_square_to_lufs(st.mean_square_abs) + REL_GATE_LU:
                st.n_rel += 1
                st.mean_square_rel += self._weight(st.n_rel, self._estimate_weight) * (block_ms - st.mean_square_rel)
                target = self.target_lufs - mean_square_to_lufs(st.mean_square_rel)
                st.target_db = float(np.clip(target, GAIN_MIN_DB, GAIN_MAX_DB))
        st.gain_db = self._smoothed_gain_db()
        st.gain_start = st.gain_end
        st.gain_end = 10.0 ** (st.gain_db / 20.0)
        st.pos = 0

    def completed_blocks(self, x: np.ndarray) -> np.ndarray:
        """The input blocks (m, block_len) that the float64 1-D chunk `x` completes (the current block's samples
        so far, then x's), in order; nothing is changed."""
        st, length = self.state, self.block_len
        count = (st.pos + x.shape[0]) // length
        if count == 0:
            return np.zeros((0, length))
        return np.concatenate([st.block[: st.pos], x[: count * length - st.pos]]).reshape(count, length)

    def k_weighted_mean_squares(self, blocks: np.ndarray) -> np.ndarray:
        """The K-weighted mean square of each of the blocks (m, block_len) that follow the current one's start, the
        filter state moved past them."""
        weighted, self.state.zi = self._filter.filter(blocks.reshape(-1), self.state.zi)
        return np.square(weighted.reshape(blocks.shape)).mean(axis=1)

    def process(self, chunk: np.ndarray) -> np.ndarray:
        """Apply the gain to a mono chunk of any length (float64 out); state carries over."""
        x = np.asarray(chunk, dtype=np.float64).reshape(-1)
        return self.apply(x, self.k_weighted_mean_squares(self.completed_blocks(x)))

    def apply(self, x: np.ndarray, mean_squares: np.ndarray) -> np.ndarray:
        """The second half of `process`: the gain on x (float64, 1-D), given the K-weighted mean squares of the blocks
        it completes (`k_weighted_mean_squares` of `completed_blocks`)."""
        out = np.empty_like(x)
        st = self.state
        i = done = 0
        while i < x.shape[0]:
            take = min(self.block_len - st.pos, x.shape[0] - i)
            st.block[st.pos : st.pos + take] = x[i : i + take]
            ramp = self._ramp[st.pos : st.pos + take]
            out[i : i + take] = x[i : i + take] * (st.gain_start + (st.gain_end - st.gain_start) * ramp)
            st.pos += take
            i += take
            if st.pos == self.block_len:
                self._finish_block(float(mean_squares[done]))
                done += 1
        return out


def process_many(gains: list[CausalGain], chunks: list[np.ndarray]) -> list[np.ndarray]:
    """`process` of one float64 1-D chunk per gain (one sample rate): the blocks completed by exactly one chunk's
    worth of audio, the usual case when many avatars each send a frame, are K-weighted in one filter call over their
    rows; the same samples as separate calls (each row is its own product)."""
    blocks = [gain.completed_blocks(chunk) for gain, chunk in zip(gains, chunks)]
    squares: dict[int, np.ndarray] = {}
    rows = [r for r, b in enumerate(blocks) if b.shape[0] == 1]
    if len(rows) > 1 and len({gains[r].sr for r in rows}) == 1:
        weighted, states = gains[rows[0]]._filter.filter(
            np.concatenate([blocks[r] for r in rows]), np.stack([gains[r].state.zi for r in rows])
        )
        for k, r in enumerate(rows):
            gains[r].state.zi = states[k]
            squares[r] = np.square(weighted[k : k + 1]).mean(axis=1)
    for r, gain in enumerate(gains):
        if r not in squares:
            squares[r] = gain.k_weighted_mean_squares(blocks[r])
    return [gain.apply(chunk, squares[r]) for r, (gain, chunk) in enumerate(zip(gains, chunks))]


def apply_causal_gain(x: np.ndarray, sr: int, target_lufs: float = TARGET_LUFS) -> np.ndarray:
    """The causal gain rule over a whole signal at once (identical to streaming it in chunks)."""
    return CausalGain(sr, target_lufs).process(x)
