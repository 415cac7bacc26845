"""A whole `gesturecast bench` run: load or make the checkpoint, measure every figure for every step backend, and
gather them with the machine, the model and the target checks into one report."""

from __future__ import annotations

import dataclasses
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.core.threads import set_threads
from gesturecast.model.inference.backends import make_step_backend
from gesturecast.model.inference.int8 import quantize_model
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.nets.networks import parameter_counts
from gesturecast.stream.tools.bench.batching import (
    avatar_frame_costs,
    batched_costs,
    batched_decode_costs,
    streams_at_30fps,
)
from gesturecast.stream.tools.bench.frame_costs import frame_report, per_stream_p50_ms
from gesturecast.stream.tools.bench.inputs import checkpoint_for
from gesturecast.stream.tools.bench.launch import first_pose
from gesturecast.stream.tools.bench.machine import cpu_name, library_versions, read_bandwidth_gb_s, rss_mb
from gesturecast.stream.tools.bench.offline import offline_throughput
from gesturecast.stream.tools.bench.settings import BenchSettings
from gesturecast.stream.tools.bench.targets import target_checks

#: The step variants measured: name -> (backend, precision). "numpy" is the default fp32 path, "fp32" torch's, "int8"
#: the default int8 one (the numpy step with onnxruntime's int8 products).
VARIANTS = {"numpy": ("numpy", "fp32"), "fp32": ("torch", "fp32"), "int8": ("numpy", "int8"), "onnx": ("onnx", "fp32")}
#: The step backends `gesturecast stream --avatars` can batch (BatchedGenerator): the onnx figures are the
#: batched step alone, for comparison, and do not count towards the streams targets.
AVATAR_BACKENDS = ("numpy", "fp32", "int8")


def model_summary(spec: str, model: PretrainedModel, random_weights: bool) -> dict[str, Any]:
    """What was measured."""
    generator_bytes = sum(p.numel() * p.element_size() for p in model.model.generator.parameters())
    return {
        "spec": spec,
        "config": model.config.name,
        "weights": "random (untrained)" if random_weights else "checkpoint",
        "checkpoint": None if random_weights else str(model.path),
        "joints": model.skeleton.num_joints,
        "pose_dim": model.layout.dim,
        "gru_size": model.model.generator.gru_size,
        "parameters": parameter_counts(model.model),
        "generator_fp32_mb": generator_bytes / 1e6,
    }


def run_bench(spec: str, settings: BenchSettings, progress: Callable[[str], None] = lambda _: None) -> dict[str, Any]:
    """Measure everything for `spec` (small, paper, a config TOML or a checkpoint); returns the report."""
    set_threads(1)
    report: dict[str, Any] = {"load_average_start": list(os.getloadavg())}
    with tempfile.TemporaryDirectory(prefix="gesturecast-bench-") as workdir:
        checkpoint, random_weights = checkpoint_for(spec, Path(workdir))
        model = PretrainedModel.load(checkpoint)
        report["model"] = model_summary(spec, model, random_weights)
        bandwidth = read_bandwidth_gb_s()
        report["machine"] = {
            "cpu": cpu_name(),
            "cores": os.cpu_count(),
            "intra_op_threads": torch.get_num_threads(),
            "read_bandwidth_gb_s": bandwidth,
            "generator_fp32_floor_ms": report["model"]["generator_fp32_mb"] / bandwidth,
            **library_versions(),
        }
        report["settings"] = dataclasses.asdict(settings)
        backends, report["skipped"] = {}, {}
        for name, (backend, precision) in VARIANTS.items():
            progress(f"preparing {name}")
            try:
                backends[name] = make_step_backend(model, backend, precision)
            except GesturecastError as exc:  # onnxruntime not installed: measure the rest
                report["skipped"][name] = str(exc)
        report["frame"], report["batched"] = {}, {}
        for name, backend in backends.items():
            progress(f"per-frame costs, {name}")
            report["frame"][name] = frame_report(model, backend, settings)
        progress("batched decoding")
        report["batched_decode"] = batched_decode_costs(model, settings)
        for name, backend in backends.items():
            progress(f"batched steps, {name}")
            batched = batched_costs(model, backend, settings)
            frame = report["frame"][name]
            unbatched = per_stream_p50_ms(frame, ("audio_features", "retarget", "publish"))
            report["batched"][name] = {
                "steps": batched,
                "streams_at_30fps": streams_at_30fps(batched),
                "per_stream_p50_ms": per_stream_p50_ms(frame),
                "streams_at_30fps_with_per_stream_work": streams_at_30fps(batched, per_stream_p50_ms(frame)),
                "streams_at_30fps_with_batched_decode": streams_at_30fps(batched, unbatched, report["batched_decode"]),
            }
        report["avatars"] = {}
        for name in AVATAR_BACKENDS:
            if name in backends:
                progress(f"many avatars in one process, {name}")
                frames = avatar_frame_costs(model, backends[name], settings)
                report["avatars"][name] = {"frames": frames, "streams_at_30fps": streams_at_30fps(frames)}
        progress("offline generation")
        int8_model = dataclasses.replace(model, networks=quantize_model(model.model))
        report["offline"] = {
            "fp32": offline_throughput(model, settings.offline_seconds),
            "int8": offline_throughput(int8_model, settings.offline_seconds),
        }
        report["launch"] = {}
        for name in backends:
            backend, precision = VARIANTS[name]
            progress(f"launch to first pose, {name}")
            report["launch"][name] = first_pose(checkpoint, backend, precision)
    report["process"] = rss_mb()
    report["targets"] = target_checks(report)
    report["load_average_end"] = list(os.getloadavg())
    return report
