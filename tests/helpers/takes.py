"""Hand-made evaluation takes: a style vector and a label, with empty features and files that are never read."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gesturecast.model.evaluation.split import EvalTake
from gesturecast.model.synth.style import AXES


def make_take(name: str, label: str, style: list[float], group: int = 0) -> EvalTake:
    """A take of `label` whose style vector starts with `style` (the other axes 0.5)."""
    vector = np.array(style + [0.5] * (len(AXES) - len(style)))
    empty = np.zeros((1, 1))
    return EvalTake(name, label, vector, False, empty, empty, Path(f"{name}.wav"), Path(f"{name}.bvh"), group)
