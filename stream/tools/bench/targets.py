"""The bench's targets, a project decision kept in one table: docs/design.md ("Performance") states them and
docs/performance.md sets the measured figures against them. Which of them a report meets."""

from __future__ import annotations

from typing import Any

#: The targets (one thread) by the model they are stated for: the paper size, and the shipped default model.
#: The fp32 ones are checked for each fp32 backend that ran (suffix _numpy, none for torch, _onnx).
TARGETS = {
    "paper": {
        "generator_p50_ms_fp32": 3.0,
        "generator_p50_ms_int8": 1.2,
        "frame_p99_ms_fp32": 6.0,
        "streams_int8": 32,
        "streams_fp32": 24,
        "offline_x_real_time": 10.0,
    },
    "default": {"frame_p99_ms_fp32": 2.0, "streams_best": 100},
}
#: Variants whose whole frame the fp32 frame target applies to, and the suffix of their check.
FP32_FRAME_CHECKS = {"numpy": "_numpy", "fp32": "", "onnx": "_onnx"}
HIGHER_IS_BETTER = {"streams_int8", "streams_fp32", "streams_best", "offline_x_real_time"}


def target_checks(report: dict[str, Any]) -> dict[str, Any]:
    """The performance targets next to the measured figures: the default model's for the default
    config, else the paper size's (which apply only to a paper-size run). The fp32 targets are checked for every
    fp32 backend that ran (numpy, torch, onnxruntime; the generator split exists for numpy and torch)."""
    frame, offline = report["frame"], report["offline"]
    streams = {name: a["streams_at_30fps"] for name, a in report["avatars"].items()}
    frames = {
        f"frame_p99_ms_fp32{suffix}": frame[name]["frame"]["p99_ms"]
        for name, suffix in FP32_FRAME_CHECKS.items()
        if name in frame
    }
    if report["model"]["config"] == "default":
        stated_for = "default"
        measured = {**frames, "streams_best": max(streams.values())}
    else:
        stated_for = "paper"
        generators = {
            f"generator_p50_ms_fp32{FP32_FRAME_CHECKS[name]}": frame[name]["components"]["generator"]["p50_ms"]
            for name in ("numpy", "fp32")
            if name in frame
        }
        measured = {
            **generators,
            "generator_p50_ms_int8": frame["int8"]["components"]["generator"]["p50_ms"],
            **frames,
            "streams_int8": streams["int8"],
            **{
                f"streams_fp32{FP32_FRAME_CHECKS[name]}": streams[name] for name in ("numpy", "fp32") if name in streams
            },
            "offline_x_real_time": offline["fp32"]["x_real_time"],
        }
    checks = {}
    for name, value in measured.items():
        base = name.removesuffix("_numpy").removesuffix("_onnx")  # the fp32 target applies to every fp32 backend
        goal = TARGETS[stated_for][base]
        checks[name] = {
            "target": goal,
            "measured": value,
            "met": value >= goal if base in HIGHER_IS_BETTER else value <= goal,
        }
    return {"stated_for": stated_for, "applies": report["model"]["config"] == stated_for, "checks": checks}
