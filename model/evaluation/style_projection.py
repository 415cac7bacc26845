"""The 2-D projection of the style embeddings: PCA of the test takes' exemplar embeddings, and how strongly each
style axis follows its first two components."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from gesturecast.model.evaluation.metrics import pca_2d, pearson_r
from gesturecast.model.evaluation.split import EvalTake
from gesturecast.model.synth.style import AXES


def style_projection(
    takes: Sequence[EvalTake], distributions: Sequence[tuple[np.ndarray, np.ndarray]]
) -> dict[str, Any]:
    """PCA of the exemplar embeddings (mu) of all test takes; how strongly each style axis follows PC1 or PC2."""
    mu = np.stack([m for m, _ in distributions])
    projection, share = pca_2d(mu)
    styles = np.stack([t.style for t in takes])
    follow = {}
    for i, axis in enumerate(AXES):
        r = [abs(pearson_r(projection[:, k], styles[:, i])) for k in range(2)]
        follow[axis] = max((v for v in r if not math.isnan(v)), default=math.nan)
    return {
        "explained_variance": share.tolist(),
        "axis_abs_r_with_pc": follow,
        "points": [
            {"name": t.name, "pc": p.tolist(), "style": dict(zip(AXES, t.style.tolist()))}
            for t, p in zip(takes, projection)
        ],
    }
