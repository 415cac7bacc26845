"""Range checks of numeric options that several commands share, so a value the libraries cannot take (a seed
beyond 64 bits, zero threads) is one clear line instead of a traceback from deep inside torch or numpy."""

from __future__ import annotations

import math

from gesturecast.model.core.errors import GesturecastError

#: Seeds must fit torch's generator (a signed 64-bit integer).
MAX_SEED = 2**63 - 1


def check_seed(seed: int, count: int = 1) -> int:
    """`seed` when it and the `count` - 1 seeds after it (one per variation) lie in 0..MAX_SEED, else
    GesturecastError."""
    if not 0 <= seed <= MAX_SEED - max(count, 1) + 1:
        raise GesturecastError(f"--seed must be a whole number from 0 to {MAX_SEED - max(count, 1) + 1}, got {seed}")
    return seed


def check_threads(threads: int) -> int:
    """`threads` when it is at least 1, else GesturecastError."""
    if threads < 1:
        raise GesturecastError(f"--threads must be at least 1, got {threads}")
    return threads


def check_range(flag: str, value: float, high: float, low: float = 0.0) -> float:
    """`value` when it is a number from `low` to `high` (not NaN), else GesturecastError naming `flag`."""
    if not low <= value <= high:
        raise GesturecastError(f"{flag} must be a number from {low:g} to {high:g}, got {value}")
    return value


def parse_point(flag: str, text: str, high: float) -> tuple[float, float]:
    """`text` "X,Y" as two numbers each from -`high` to `high` (not NaN), else GesturecastError naming `flag`."""
    parts = text.split(",")
    try:
        x, y = (float(part) for part in parts) if len(parts) == 2 else (math.nan, math.nan)
    except ValueError:
        x = y = math.nan
    if not (-high <= x <= high and -high <= y <= high):
        raise GesturecastError(f"{flag} must be X,Y with each a number from {-high:g} to {high:g}, got {text!r}")
    return x, y
