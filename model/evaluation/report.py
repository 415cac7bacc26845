"""The evaluation report as `gesturecast evaluate` prints it (a table) and writes it (strict JSON)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from gesturecast.model.core.atomic import atomic_write
from gesturecast.model.evaluation.targets import (
    TARGET_BC_RATIO,
    TARGET_HEAD_SPEED_SHARE,
    TARGET_HELLINGER,
    TARGET_LR_CORR_GAP,
    TARGET_REAL_SPEECH,
    TARGET_STABILITY,
)
from gesturecast.model.evaluation.timing import BC_SIGMA


def fmt(value: float | None, digits: int = 2) -> str:
    """A number for the table and the plot titles ('-' for NaN or missing)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return f"{value:.{digits}f}"


def format_table(report: dict[str, Any]) -> str:
    """The human-readable summary printed by `gesturecast evaluate`."""
    fid = report["style_fidelity"]
    mean_column = f"r all, mean of {fid['draws']['draws']} draws"
    lines = [
        f"style fidelity: Pearson r across {fid['takes']} takes ({fid['held_out_takes']} in the held-out region "
        f"{report['region']}), generated vs ground truth; exemplar = nearest other take "
        f"(mean style distance {fid['exemplar_style_distance_mean']:.2f})",
        f"  {'statistic':<14}{'r all':>8}{'r held-out':>12}{'r outside':>11}{'r vs exemplar':>15}"
        f"{'ceiling':>9}{'truth mean':>12}{'gen mean':>10}{mean_column:>24}",
    ]
    for axis, s in fid["statistics"].items():
        lines.append(
            f"  {axis:<14}{fmt(s['r_all']):>8}{fmt(s['r_held_out']):>12}{fmt(s['r_outside']):>11}"
            f"{fmt(s['r_vs_exemplar']):>15}{fmt(s['r_exemplar_truth']):>9}{fmt(s['mean_truth']):>12}"
            f"{fmt(s['mean_generated']):>10}{fmt(fid['draws']['r_all'][axis]):>24}"
        )
    lines.append(f"timing (hands; BC sigma {BC_SIGMA} s)      {'all':>22}{'held-out':>22}")
    rows = [
        ("BC generated / ground truth", lambda t: f"{fmt(t.get('bc_generated'))} / {fmt(t.get('bc_ground_truth'))}"),
        (f"BC ratio (target >= {TARGET_BC_RATIO})", lambda t: fmt(t.get("bc_ratio"))),
        ("BC ground truth, other audio", lambda t: fmt(t.get("bc_ground_truth_mismatched_audio"))),
        (
            "BC every minimum gen / truth",
            lambda t: "/".join(fmt(v) for v in t["bc_every_minimum"].values()) if "bc_every_minimum" in t else "-",
        ),
        (f"speed Hellinger (<= {TARGET_HELLINGER})", lambda t: fmt(t.get("hellinger_hand_speed"), 3)),
        (
            "hand speed cm/s gen / truth",
            lambda t: "/".join(fmt(v, 1) for v in t["hand_speed_mean"].values()) if "hand_speed_mean" in t else "-",
        ),
        (
            "accel. cm/s2 gen / truth",
            lambda t: "/".join(fmt(v, 0) for v in t["acceleration"].values()) if "acceleration" in t else "-",
        ),
        ("jerk cm/s3 gen / truth", lambda t: "/".join(fmt(v, 0) for v in t["jerk"].values()) if "jerk" in t else "-"),
    ]
    for label, cell in rows:
        lines.append(f"  {label:<36}{cell(report['timing']['all']):>22}{cell(report['timing']['held_out']):>22}")
    div, stab = report["diversity"], report["stability"]
    lines.append(
        f"diversity: {div['variations']} style samples x {div['takes']} takes: mean pairwise distance "
        f"{fmt(div['pairwise_cm'])} cm (generated vs ground truth: {fmt(div['position_error_vs_truth_cm'])} cm)"
    )
    compared = (
        f"minute {stab['compared_minute'] + 1} (the same audio and choices: the test speech and the draws loop every "
        f"{stab['loop_minutes']} min)"
        if stab["same_audio"]
        else "the last minute (other audio: too short to loop)"
    )
    lines.append(
        f"stability: {stab['minutes']:.0f} min closed loop x {stab['streams']} styles: finite {stab['finite']}, "
        f"minute 1 vs {compared}: Hellinger {fmt(stab['hellinger_first_same_audio'], 3)} (target <= "
        f"{TARGET_STABILITY}); vs the last minute {fmt(stab['hellinger_first_last'], 3)}"
        + (
            ""
            if stab["hellinger_between_seeds"] is None
            else f"; two seeds' minute 1 (no drift) {fmt(stab['hellinger_between_seeds'], 3)}"
        )
    )
    proj = report["style_projection"]
    lines.append(
        "style embeddings PCA: variance "
        + ", ".join(fmt(v) for v in proj["explained_variance"])
        + "; |r| with PC1/PC2: "
        + ", ".join(f"{a} {fmt(v)}" for a, v in proj["axis_abs_r_with_pc"].items())
    )
    human = report.get("humanlike")
    if human:
        truth, made = human["truth"], human["generated"]
        lines.append(
            f"human-likeness over {human['takes']} takes, generated / ground truth: L/R wrist-height r "
            f"{fmt(made['lr_height_corr'])} / {fmt(truth['lr_height_corr'])} (gap {fmt(human['lr_corr_gap'])}, "
            f"target <= {TARGET_LR_CORR_GAP}), head speed {fmt(made['head_speed'], 1)} / "
            f"{fmt(truth['head_speed'], 1)} deg/s ({fmt(human['head_speed_share'])}x, target >= "
            f"{TARGET_HEAD_SPEED_SHARE}x), wrist sideways std {fmt(made['wrist_sideways_std'], 1)} / "
            f"{fmt(truth['wrist_sideways_std'], 1)} cm, near-copies {fmt(made['near_copy'], 0)} / "
            f"{fmt(truth['near_copy'], 0)} %"
        )
    real = report.get("real_speech")
    if real:
        lines.append(
            f"real speech ({', '.join(real['files'])}): hand speed speaking {fmt(real['speaking_speed'], 1)} "
            f"vs pauses {fmt(real['silence_speed'], 1)} cm/s, ratio {fmt(real['ratio'])} "
            f"(target >= {TARGET_REAL_SPEECH})"
        )
    met = report["targets"]
    flat = {
        **{f"r {a}": v for a, v in met["style_r_all"].items()},
        **{k: v for k, v in met.items() if isinstance(v, bool)},
    }
    lines.append("targets met: " + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in flat.items()))
    return "\n".join(lines)


def _json_safe(value: Any) -> Any:
    """NaN and infinities become null (strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def write_json(report: dict[str, Any], path: str | Path) -> None:
    """Write the report as strict JSON (NaN as null)."""
    with atomic_write(Path(path)) as stream:
        json.dump(_json_safe(report), stream, indent=1)
        stream.write("\n")
