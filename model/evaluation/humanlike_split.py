"""Human-likeness on the procedural test split: the statistics of model/features/humanlike.py for the ground truth
and the generated motion of every take, averaged, so the model's independence of the hands and head activity can be
compared with those of the data it learned from."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from gesturecast.model.evaluation.decoding import unit_scale
from gesturecast.model.evaluation.targets import TARGET_HEAD_SPEED_SHARE, TARGET_LR_CORR_GAP
from gesturecast.model.features.humanlike import STATISTICS, humanlike_statistics
from gesturecast.model.features.motion_decoding import features_to_motion
from gesturecast.model.inference.pretrained import PretrainedModel

#: The statistics averaged here (pause drops need pauses, which the split's cut segments do not keep).
KEYS = tuple(key for key in STATISTICS if key != "pause_drops")


def humanlike_split(
    model: PretrainedModel, truth: Sequence[np.ndarray], generated: Sequence[np.ndarray]
) -> dict[str, Any]:
    """Mean statistics of ground truth and generated takes (raw pose features (T, D) each), and the two checks:
    the generated left/right wrist-height correlation within TARGET_LR_CORR_GAP of the truth's, and head speed at
    least TARGET_HEAD_SPEED_SHARE of it."""
    scale = unit_scale(model)

    def mean(takes: Sequence[np.ndarray]) -> dict[str, float]:
        rows = [
            humanlike_statistics(features_to_motion(f, model.layout, model.skeleton, model.fps), None, scale)
            for f in takes
        ]
        return {key: float(np.mean([row[key] for row in rows])) for key in KEYS}

    data, made = mean(truth), mean(generated)
    return {
        "takes": len(truth),
        "truth": data,
        "generated": made,
        "lr_corr_gap": abs(made["lr_height_corr"] - data["lr_height_corr"]),
        "head_speed_share": made["head_speed"] / max(data["head_speed"], 1e-9),
        "passed": bool(
            abs(made["lr_height_corr"] - data["lr_height_corr"]) <= TARGET_LR_CORR_GAP
            and made["head_speed"] >= TARGET_HEAD_SPEED_SHARE * data["head_speed"]
        ),
    }
