"""Style fidelity: how well the style statistics of generated motion follow the ground truth across the test
takes, against what copying each exemplar exactly would score."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from gesturecast.model.evaluation.metrics import pearson_r
from gesturecast.model.evaluation.split import EvalTake
from gesturecast.model.synth.style import AXES, STATISTICS


def style_fidelity(
    takes: Sequence[EvalTake],
    exemplars: Sequence[int],
    truth: Sequence[dict[str, float]],
    generated: Sequence[dict[str, float]],
) -> dict[str, Any]:
    """Pearson r across takes, per statistic, of generated vs ground truth (all, held-out region, outside), of
    generated vs the exemplar's ground truth, and of the ground truth vs the exemplar's ground truth (what a model
    that reproduced its exemplar's style exactly would score: the ceiling the exemplars allow); with the per-take
    numbers."""
    inside = np.array([t.in_region for t in takes])
    statistics = {}
    for axis in AXES:
        gen = np.array([g[axis] for g in generated])
        true = np.array([t[axis] for t in truth])
        statistics[axis] = {
            "statistic": STATISTICS[axis],
            "r_all": pearson_r(gen, true),
            "r_held_out": pearson_r(gen[inside], true[inside]),
            "r_outside": pearson_r(gen[~inside], true[~inside]),
            "r_vs_exemplar": pearson_r(gen, true[list(exemplars)]),
            "r_exemplar_truth": pearson_r(true, true[list(exemplars)]),
            "mean_truth": float(true.mean()),
            "mean_generated": float(gen.mean()),
        }
    distance = [float(np.linalg.norm(takes[e].style - t.style)) for t, e in zip(takes, exemplars)]
    per_take = [
        {
            "name": t.name,
            "label": t.label,
            "in_region": t.in_region,
            "exemplar": takes[e].name,
            "exemplar_style_distance": d,
            "truth": tr,
            "generated": g,
        }
        for t, e, d, tr, g in zip(takes, exemplars, distance, truth, generated)
    ]
    return {
        "takes": len(takes),
        "held_out_takes": int(inside.sum()),
        "statistics": statistics,
        "exemplar_style_distance_mean": float(np.mean(distance)),
        "per_take": per_take,
    }
