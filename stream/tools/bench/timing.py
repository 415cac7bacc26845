"""Timing samples as the bench reports them (p50, p99 and minimum in milliseconds) and the 30 fps frame budget
they are held to."""

from __future__ import annotations

import numpy as np

FRAME_BUDGET_MS = 1000.0 / 30.0


def percentiles(seconds: list[float] | np.ndarray) -> dict[str, float]:
    """p50, p99 and the minimum (the cost when nothing else ran: a floor on a loaded machine) in
    milliseconds of timing samples given in seconds, and their count."""
    values = np.asarray(seconds, dtype=np.float64) * 1000.0
    p50, p99 = np.percentile(values, [50, 99])
    return {"p50_ms": float(p50), "p99_ms": float(p99), "min_ms": float(values.min()), "n": int(values.size)}
