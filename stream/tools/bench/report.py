"""The bench report as `gesturecast bench` prints it: per-frame parts, batched steps, avatars, offline speed,
launch, memory and the target checks."""

from __future__ import annotations

from typing import Any

from gesturecast.stream.tools.bench.batching import BATCHES
from gesturecast.stream.tools.bench.frame_costs import COMPONENTS


def _cost(entry: dict[str, float] | None) -> str:
    """'p50 / p99' in ms, or a dash."""
    return "       -" if entry is None else f"{entry['p50_ms']:7.3f} / {entry['p99_ms']:7.3f}"


def format_report(report: dict[str, Any]) -> str:
    """The report as the text `gesturecast bench` prints."""
    m = report["model"]
    lines = [
        f"model: {m['spec']} (config {m['config']}, {m['weights']} weights), {m['joints']} joints, "
        f"pose dim {m['pose_dim']}, generator {m['generator_fp32_mb']:.1f} MB fp32",
        f"machine: {report['machine']['cpu']}, {report['machine']['cores']} cores, 1 intra-op thread; "
        f"load average {report['load_average_start'][0]:.2f} at start, {report['load_average_end'][0]:.2f} at end; "
        f"read bandwidth {report['machine']['read_bandwidth_gb_s']:.1f} GB/s -> fp32 generator floor "
        f"{report['machine']['generator_fp32_floor_ms']:.2f} ms",
        "",
        "per frame, ms p50 / p99       " + "".join(f"{name:>20}" for name in report["frame"]),
    ]
    for part in COMPONENTS:
        lines.append(f"  {part:<28}" + "".join(f"{_cost(f['components'][part]):>20}" for f in report["frame"].values()))
    lines.append(
        f"  {'sum of parts (p50)':<28}"
        + "".join(f"{f['component_sum_p50_ms']:>20.3f}" for f in report["frame"].values())
    )
    lines.append(
        f"  {'whole frame (real path)':<28}" + "".join(f"{_cost(f['frame']):>20}" for f in report["frame"].values())
    )
    lines.append(
        f"  {'real-time factor (p50)':<28}"
        + "".join(f"{f['real_time_factor']:>20.4f}" for f in report["frame"].values())
    )
    lines += ["", "batched model step (encoder + generator), ms p50 / p99"]
    for batch in BATCHES:
        lines.append(
            f"  B = {batch:<24}" + "".join(f"{_cost(b['steps'][str(batch)]):>20}" for b in report["batched"].values())
        )
    lines.append(
        f"  {'streams at 30 fps (step)':<28}"
        + "".join(f"{b['streams_at_30fps']:>20}" for b in report["batched"].values())
    )
    lines.append(
        f"  {'  + per-stream work':<28}"
        + "".join(f"{b['streams_at_30fps_with_per_stream_work']:>20}" for b in report["batched"].values())
    )
    lines.append(
        f"  {'  + ..., decode batched':<28}"
        + "".join(f"{b['streams_at_30fps_with_batched_decode']:>20}" for b in report["batched"].values())
    )
    lines.append(
        "  batched decode p50 / p99: "
        + ", ".join(f"B={b} {_cost(c).strip()}" for b, c in report["batched_decode"].items())
    )
    lines += [
        "",
        "B avatars in one process, whole frame (the path of stream --avatars), ms p50 / p99"
        + "".join(f"{name:>20}" for name in report["avatars"]),
    ]
    for batch in BATCHES:
        lines.append(
            f"  B = {batch:<24}" + "".join(f"{_cost(a['frames'][str(batch)]):>20}" for a in report["avatars"].values())
        )
    lines.append(
        f"  {'avatars at 30 fps (p99)':<28}"
        + "".join(f"{a['streams_at_30fps']:>20}" for a in report["avatars"].values())
    )
    lines += [
        "  (the streams targets count these; the batched-step estimates above include onnx, which --avatars "
        "does not batch)",
        "",
        "offline generate: "
        + ", ".join(f"{name} {o['x_real_time']:.1f}x real time" for name, o in report["offline"].items()),
        "launch to first pose: "
        + ", ".join(
            f"{name} {run['first_pose_s']:.2f} s (RSS {run['rss_mb']:.0f} MB)" for name, run in report["launch"].items()
        ),
        f"this process: RSS {report['process']['rss_mb']:.0f} MB, peak {report['process']['peak_rss_mb']:.0f} MB",
    ]
    targets = report["targets"]
    size = f"the {targets['stated_for']} " + ("model" if targets["stated_for"] == "default" else "size")
    lines += ["", f"targets (stated for {size}" + ("" if targets["applies"] else "; this run is not that size") + "):"]
    for name, check in targets["checks"].items():
        lines.append(
            f"  {name:<28} target {check['target']:>6}  measured {check['measured']:>8.3f}  "
            + ("met" if check["met"] else "MISSED")
        )
    lines += [f"skipped {name}: {why}" for name, why in report["skipped"].items()]
    if m["weights"].startswith("random"):
        lines.append("note: random (untrained) weights: costs do not depend on the weights' values")
    return "\n".join(lines)
