"""Time curves shared by the procedural motion rules: keyframe easing, band-limited noise and event pulses."""

from __future__ import annotations

import numpy as np


def lerp(a: float, b: float, t: float) -> float:
    """a + (b - a) t: a style axis t in [0, 1] picks a value between a and b."""
    return a + (b - a) * t


def minimum_jerk(times: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Interpolate keyframes (K,), (K, D) at times t with minimum-jerk easing (zero velocity at each key)."""
    if len(times) == 1:
        return np.broadcast_to(values[0], (len(t), values.shape[1])).copy()
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    tau = np.clip((t - times[i]) / (times[i + 1] - times[i]), 0.0, 1.0)
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    return values[i] + (values[i + 1] - values[i]) * s[:, None]


def smooth_noise(
    rng: np.random.Generator, t: np.ndarray, dims: int, low: float, high: float, terms: int = 5
) -> np.ndarray:
    """Band-limited noise (T, dims) of unit RMS: random sinusoids with frequencies in [low, high] Hz."""
    freq = rng.uniform(low, high, (terms, dims))
    phase = rng.uniform(0.0, 2.0 * np.pi, (terms, dims))
    return np.sin(2.0 * np.pi * freq[None] * t[:, None, None] + phase[None]).sum(axis=1) / np.sqrt(terms / 2.0)


def events_pulse(times: np.ndarray, t: np.ndarray, before: float, after: float) -> np.ndarray:
    """Raised-cosine bumps (T, N) peaking at each time, rising over `before`, falling over `after`."""
    d = t[:, None] - times[None, :]
    rise = 0.5 * (1.0 + np.cos(np.pi * np.clip(-d / before, 0.0, 1.0)))
    fall = 0.5 * (1.0 + np.cos(np.pi * np.clip(d / after, 0.0, 1.0)))
    return np.where(d < 0, rise, fall)


def weighted_pulses(times: np.ndarray, weights: np.ndarray, t: np.ndarray, before: float, after: float) -> np.ndarray:
    """Sum (T,) of `events_pulse` bumps scaled by their weights (zeros when there are none)."""
    if len(times) == 0:
        return np.zeros(len(t))
    return events_pulse(times, t, before, after) @ weights


def stances(
    rng: np.random.Generator, t: np.ndarray, duration: float, spread: float, hold: tuple[float, float], move: float
) -> np.ndarray:
    """A value (T,) that stays at random levels (±spread) for `hold` seconds and moves between them in `move` s."""
    keys_t, keys_v = [0.0], [rng.uniform(-spread, spread)]
    while keys_t[-1] < duration:
        start = keys_t[-1] + rng.uniform(*hold)
        keys_t += [start, start + move * rng.uniform(0.7, 1.4)]
        keys_v += [keys_v[-1], rng.uniform(-spread, spread)]
    return minimum_jerk(np.array(keys_t), np.array(keys_v)[:, None], t)[:, 0]
