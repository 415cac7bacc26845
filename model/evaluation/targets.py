"""The evaluation's targets, a project decision kept in one table (docs/evaluation.md states them), and which of
them a report meets."""

from __future__ import annotations

from typing import Any

#: Pearson r of every style statistic, generated vs ground truth, across the test takes.
TARGET_R = 0.9
#: Generated beat consistency over the ground truth's.
TARGET_BC_RATIO = 0.9
#: Hellinger distance between the generated and ground-truth hand-speed profiles (at most).
TARGET_HELLINGER = 0.15
#: Closed-loop drift: Hellinger distance between the first minute's hand speeds and a later one's (at most).
TARGET_STABILITY = 0.05
#: Real speech: mean hand speed while speaking over that in the pauses.
TARGET_REAL_SPEECH = 1.5
#: Test split: generated left/right wrist-height correlation at most this far from the data's.
TARGET_LR_CORR_GAP = 0.15
#: Test split: generated head speed relative to the chest at least this share of the data's.
TARGET_HEAD_SPEED_SHARE = 0.8


def targets(report: dict[str, Any]) -> dict[str, Any]:
    """Which targets the figures meet (docs/evaluation.md lists them)."""
    stats = report["style_fidelity"]["statistics"]
    timing = report["timing"]["all"]
    out = {
        "style_r_all": {a: bool(s["r_all"] >= TARGET_R) for a, s in stats.items()},
        "style_r_held_out": {a: bool(s["r_held_out"] >= TARGET_R) for a, s in stats.items()},
        "bc_ratio": bool(timing["bc_ratio"] >= TARGET_BC_RATIO),
        "hellinger_hand_speed": bool(timing["hellinger_hand_speed"] <= TARGET_HELLINGER),
        "stability": bool(report["stability"]["passed"]),
    }
    if report.get("humanlike"):
        out["humanlike"] = bool(report["humanlike"]["passed"])
    if report.get("real_speech"):
        out["real_speech_ratio"] = bool(report["real_speech"]["passed"])
    return out
