"""The held-out style region (`--region height>0.7,extent<0.4`): parsing it, testing a style against it, and
drawing styles inside it for a test corpus."""

from __future__ import annotations

import math

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.synth.style import AXES, Style

DEFAULT_REGION = "height>0.7,extent<0.4"


def parse_region(text: str) -> list[tuple[str, str, float]]:
    """'height>0.7,extent<0.4' -> [('height', '>', 0.7), ('extent', '<', 0.4)]; every term must hold."""
    terms = []
    for part in text.split(","):
        op = ">" if ">" in part else "<"
        axis, _, value = part.partition(op)
        try:
            bound = float(value)
        except ValueError:
            bound = math.nan
        if axis.strip() not in AXES or not 0.0 <= bound <= 1.0:
            raise GesturecastError(
                f"--region {text!r}: expected terms like height>0.7,extent<0.4 "
                f"(axes: {', '.join(AXES)}; bounds in [0, 1])"
            )
        terms.append((axis.strip(), op, bound))
    return terms


def in_region(style: dict[str, float], region: list[tuple[str, str, float]]) -> bool:
    """Whether a style {axis: value} satisfies every term of a parsed region."""
    return all(style[a] > v if op == ">" else style[a] < v for a, op, v in region)


def held_out_styles(region: str, count: int, seed: int = 0) -> list[Style]:
    """`count` styles drawn uniformly inside a region (the constrained axes within their bounds, the others in
    [0, 1])."""
    rng = np.random.default_rng(seed)
    low, high = np.zeros(len(AXES)), np.ones(len(AXES))
    for axis, op, value in parse_region(region):
        i = AXES.index(axis)
        if op == ">":
            low[i] = max(low[i], value)
        else:
            high[i] = min(high[i], value)
    if (low >= high).any():
        raise GesturecastError(f"--region {region!r} is empty")
    return [Style.from_vector(rng.uniform(low, high)) for _ in range(count)]
