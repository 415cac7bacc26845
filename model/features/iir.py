"""IIR filtering in numpy alone: the BS.1770 K-weighting biquads and a piece-wise direct form II transposed filter.

The live path K-weights its audio for the loudness gain. `scipy.signal.lfilter` does it in C, but importing
`scipy.signal` (and pyloudnorm, which imports it) costs about a second of a stream's launch. `BlockIIR` computes the
same recursion on fixed pieces of samples with matrix products precomputed from the filter's state-space form: a
piece is cut into sub-blocks; each sub-block's output is its input through the impulse-response Toeplitz matrix plus
the free response of the state it starts from, and those start states follow from the piece's first state in one
product. Between pieces only the N-value state is carried, so a signal gives the same bits whether it is filtered at
once or a piece at a time. The state is lfilter's `zi` (direct form II transposed); the two agree to about 1e-9 of the
signal's scale (tests/model/features/test_iir.py).
"""

from __future__ import annotations

import math

import numpy as np

#: Samples per sub-block of the precomputed matrices.
BLOCK = 64


def rbj_biquad(kind: str, gain_db: float, q: float, fc: float, sr: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of an RBJ audio-EQ-cookbook biquad, normalised to a[0] = 1: `kind` "high_shelf" or "high_pass"
    (the two filters of BS.1770's K-weighting, designed as pyloudnorm's meter designs them)."""
    amplitude = 10.0 ** (gain_db / 40.0)
    w0 = 2.0 * math.pi * fc / sr
    cos, alpha = math.cos(w0), math.sin(w0) / (2.0 * q)
    if kind == "high_shelf":
        root = 2.0 * math.sqrt(amplitude) * alpha
        plus, minus = amplitude + 1.0, amplitude - 1.0
        b = amplitude * np.array([plus + minus * cos + root, -2.0 * (minus + plus * cos), plus + minus * cos - root])
        a = np.array([plus - minus * cos + root, 2.0 * (minus - plus * cos), plus - minus * cos - root])
    elif kind == "high_pass":
        b = np.array([(1.0 + cos) / 2.0, -(1.0 + cos), (1.0 + cos) / 2.0])
        a = np.array([1.0 + alpha, -2.0 * cos, 1.0 - alpha])
    else:
        raise ValueError(f"unknown biquad kind {kind!r}: use high_shelf or high_pass")
    return b / a[0], a / a[0]


class BlockIIR:
    """The filter b / a (a[0] = 1, len(b) == len(a)) over consecutive pieces of `piece` samples, a state `zi` (..., N)
    carried from one to the next."""

    def __init__(self, b: np.ndarray, a: np.ndarray, piece: int) -> None:
        b, a = np.asarray(b, dtype=np.float64), np.asarray(a, dtype=np.float64)
        if b.shape != a.shape or b.ndim != 1 or b.shape[0] < 2 or a[0] != 1.0:
            raise ValueError("BlockIIR needs b and a of one length >= 2 with a[0] == 1")
        if piece < 1:
            raise ValueError(f"BlockIIR needs a piece of at least one sample, got {piece}")
        order = b.shape[0] - 1
        self.order, self.piece = order, piece
        # state-space form of direct form II transposed, the state a row vector: s' = s A^T + x B, y = s[0] + b0 x
        transition = np.eye(order, k=1)
        transition[:, 0] = -a[1:]
        drive = b[1:] - a[1:] * b[0]
        powers = [np.eye(order)]
        for _ in range(BLOCK):
            powers.append(transition @ powers[-1])
        self._powers_t = np.stack([p.T for p in powers])  # (BLOCK + 1, N, N): (A^k)^T
        impulse = np.concatenate([[b[0]], [p[0] @ drive for p in powers[:-1]]])  # h[0] = b0, h[m] = C A^(m-1) B
        lags = np.arange(BLOCK)[:, None] - np.arange(BLOCK)[None, :]
        self._toeplitz_t = np.ascontiguousarray(np.where(lags >= 0, impulse[np.clip(lags, 0, None)], 0.0).T)
        self._free_t = np.ascontiguousarray(self._powers_t[:BLOCK, :, 0].T)  # (N, BLOCK): row i of C A^n
        # row k: what sample k of a sub-block leaves in the state at the sub-block's end, (A^(BLOCK-1-k) B)^T
        self._into_state_t = np.stack([powers[BLOCK - 1 - k] @ drive for k in range(BLOCK)])  # (BLOCK, N)
        self._carry: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def _carry_matrices(self, blocks: int) -> tuple[np.ndarray, np.ndarray]:
        """How the states at the starts of `blocks` sub-blocks follow from the piece's first state s0 and from what
        each sub-block leaves in the state, e (flattened): starts = s0 @ from_start + e @ from_blocks."""
        if blocks not in self._carry:
            n, step = self.order, self._powers_t[BLOCK]
            steps = [np.eye(n)]
            for _ in range(blocks):
                steps.append(steps[-1] @ step)
            from_blocks = np.zeros((blocks * n, blocks * n))
            for i in range(blocks):
                for j in range(i + 1, blocks):
                    from_blocks[i * n : (i + 1) * n, j * n : (j + 1) * n] = steps[j - 1 - i]
            self._carry[blocks] = np.concatenate(steps[:blocks], axis=1), from_blocks
        return self._carry[blocks]

    def filter(self, x: np.ndarray, zi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Filter `x` (..., n) from state `zi` (..., N), a piece at a time from its start (the last one may be
        shorter): the output (..., n) and the final state (..., N)."""
        x = np.asarray(x, dtype=np.float64)
        state = np.array(zi, dtype=np.float64)
        out = np.empty_like(x)
        for start in range(0, x.shape[-1], self.piece):
            out[..., start : start + self.piece], state = self._piece(x[..., start : start + self.piece], state)
        return out, state

    def _piece(self, x: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Filter one piece: all its sub-blocks at once, the last zero-padded (the filter is causal, so the padding
        changes no real sample's output; the final state is taken after the real samples)."""
        length, lead, n = x.shape[-1], x.shape[:-1], self.order
        blocks = -(-length // BLOCK)
        padded = np.zeros((*lead, blocks * BLOCK))
        padded[..., :length] = x
        padded = padded.reshape(*lead, blocks, BLOCK)
        entering = padded @ self._into_state_t  # (..., blocks, N)
        from_start, from_blocks = self._carry_matrices(blocks)
        first = state[..., None, :]  # (..., 1, N): each row its own product, so rows never change each other's bits
        flat = entering.reshape(*lead, 1, blocks * n)
        starts = (first @ from_start + flat @ from_blocks).reshape(*lead, blocks, n)
        out = (padded @ self._toeplitz_t + starts @ self._free_t).reshape(*lead, blocks * BLOCK)[..., :length]
        rest = length - (blocks - 1) * BLOCK
        tail = padded[..., -1:, :rest]
        end = starts[..., -1:, :] @ self._powers_t[rest] + tail @ self._into_state_t[BLOCK - rest :]
        return out, end[..., 0, :]
