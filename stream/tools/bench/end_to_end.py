"""`gesturecast bench --skeleton zeggs`: the whole `gesturecast stream` command on a ZEGGS-shaped model (random
weights of a model config on the 75-joint skeleton, 24 joints kept), WAV in, `--fast`: with `--record` and without,
and `--precision int8 --record`, each plain and with raw OSC, VMC and WebSocket on, alternating. Then the recorder
alone, in this process, on the poses that run recorded: its cost per frame amortised (adds and close) and the p99
of one add."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import soundfile as sf

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.core.threads import set_threads
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.geometry.skeleton import select_joints
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.nets.checkpoint import save_checkpoint
from gesturecast.stream.live.recorder import BvhRecorder
from gesturecast.stream.tools.bench.inputs import random_checkpoint_content, synthetic_speech
from gesturecast.stream.tools.bench.timing import percentiles
from gesturecast.stream.tools.bench.zeggs import zeggs_like_skeleton

SKELETONS = {"zeggs": zeggs_like_skeleton}
#: Seconds of synthetic speech streamed when no WAV is given (full run, --quick).
SECONDS, QUICK_SECONDS = 60.0, 4.0
#: Times the recorder alone replays the recorded poses (the median run is reported).
RECORDER_RUNS, QUICK_RECORDER_RUNS = 5, 1
#: Runs of the command with and without the recorder, alternating (the run of median wall time is reported).
COMMAND_RUNS, QUICK_COMMAND_RUNS = 3, 1


def _free_port(kind: int) -> int:
    """A local port of `kind` (SOCK_DGRAM or SOCK_STREAM) that nothing holds right now."""
    with socket.socket(socket.AF_INET, kind) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


#: The command's variants: name -> (record, precision, every publisher on, its row's label): the plain
#: `stream --fast [--record]` a user converting a file runs, then the same with raw OSC, VMC and WebSocket on.
VARIANTS = {
    "plain_with_recorder": (True, "fp32", False, "fp32 --record"),
    "plain_without_recorder": (False, "fp32", False, "fp32"),
    "plain_int8_with_recorder": (True, "int8", False, "int8 --record"),
    "with_recorder": (True, "fp32", True, "fp32 --record, --osc --vmc --ws"),
    "without_recorder": (False, "fp32", True, "fp32, --osc --vmc --ws"),
    "int8_with_recorder": (True, "int8", True, "int8 --record, --osc --vmc --ws"),
}


def _stream(checkpoint: Path, wav: Path, record: Path | None, precision: str, publishers: bool) -> dict[str, Any]:
    """Run `gesturecast stream --fast` at `precision` (with `--record`, with every publisher when asked) in a fresh
    process; time it whole."""
    command = [
        sys.executable,
        "-m",
        "gesturecast.stream.cli",
        "stream",
        "--model",
        str(checkpoint),
        "--wav",
        str(wav),
        "--fast",
        "--precision",
        precision,
    ]
    if publishers:
        command += ["--osc", f"127.0.0.1:{_free_port(socket.SOCK_DGRAM)}"]
        command += ["--vmc", f"127.0.0.1:{_free_port(socket.SOCK_DGRAM)}"]
        command += ["--ws", f"127.0.0.1:{_free_port(socket.SOCK_STREAM)}"]
    command += ["--record", str(record)] if record is not None else []
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, timeout=3600)
    wall = time.perf_counter() - start
    found = re.search(r"streamed (\d+) frames .* \(([\d.]+) fps\)", done.stdout)
    if done.returncode != 0 or found is None:
        raise GesturecastError(
            f"bench: gesturecast stream failed (exit {done.returncode}): {(done.stderr or done.stdout).strip()[-400:]}"
        )
    frames, audio, loop_fps = int(found[1]), sf.info(str(wav)).duration, float(found[2])
    loop = frames / loop_fps if loop_fps > 0 else float("nan")
    return {
        "frames": frames,
        "audio_s": audio,
        "command_s": wall,
        "loop_s": loop,
        "command_fps": frames / wall,
        "loop_fps": loop_fps,
        "command_s_per_audio_s": wall / audio,
        "loop_s_per_audio_s": loop / audio,
    }


def recorder_costs(model: PretrainedModel, recorded: Path, workdir: Path, runs: int) -> dict[str, Any]:
    """The recorder alone on the poses in `recorded`: ms per frame amortised (every add and the close, the median
    of `runs` replays) and the p50 / p99 of single adds (every BLOCK-th writes a block)."""
    poses = select_joints(read_bvh(recorded), model.skeleton.names)
    rotations, positions = poses.rotations.astype(np.float32), poses.positions.astype(np.float32)
    amortised, adds = [], []
    for run in range(runs):
        recorder = BvhRecorder(workdir / f"replay{run}.bvh", model.skeleton, model.full_skeleton, model.fps)
        start = time.perf_counter()
        for q, p in zip(rotations, positions):
            before = time.perf_counter()
            recorder.add(q, p)
            adds.append(time.perf_counter() - before)
        recorder.close()
        amortised.append((time.perf_counter() - start) / len(rotations))
        if not recorder.complete:
            raise GesturecastError(f"bench: {recorder.error}")
    return {
        "frames": len(rotations),
        "runs": runs,
        "amortised_ms": 1000.0 * float(np.median(amortised)),
        "add": percentiles(adds),
    }


def run_end_to_end(
    spec: str, skeleton: str, quick: bool, wav: str | None = None, progress: Callable[[str], None] = lambda _: None
) -> dict[str, Any]:
    """The report of `bench --skeleton NAME`: the whole command with and without the recorder, and the recorder."""
    set_threads(1)
    report: dict[str, Any] = {
        "mode": "end_to_end",
        "spec": spec,
        "skeleton": skeleton,
        "quick": quick,
        "load_average_start": list(os.getloadavg()),
    }
    with tempfile.TemporaryDirectory(prefix="gesturecast-bench-") as folder:
        workdir = Path(folder)
        checkpoint = workdir / f"{skeleton}.pt"
        save_checkpoint(checkpoint, random_checkpoint_content(spec, full_skeleton=SKELETONS[skeleton]()))
        model = PretrainedModel.load(checkpoint)
        report["model"] = {
            "config": model.config.name,
            "joints": model.skeleton.num_joints,
            "full_joints": model.full_skeleton.num_joints,
            "pose_dim": model.layout.dim,
            "weights": "random (untrained)",
        }
        if wav is None:
            speech = workdir / "speech.wav"
            sf.write(speech, synthetic_speech(QUICK_SECONDS if quick else SECONDS), 16000, subtype="PCM_16")
        report["wav"] = wav or "synthetic speech"
        source = Path(wav) if wav is not None else speech
        runs: dict[str, list[dict[str, Any]]] = {name: [] for name in VARIANTS}
        for run in range(QUICK_COMMAND_RUNS if quick else COMMAND_RUNS):
            progress(
                f"gesturecast stream --fast: fp32 with and without --record, int8, each plain and with every "
                f"publisher ({run + 1})"
            )
            for name, (record, precision, publishers, _) in VARIANTS.items():
                target = workdir / f"{name}.bvh" if record else None
                runs[name].append(_stream(checkpoint, source, target, precision, publishers))
        for name, results in runs.items():
            report[name] = sorted(results, key=lambda r: r["command_s"])[len(results) // 2]
            report[name]["runs"] = len(results)
        progress("the recorder alone on the recorded poses")
        report["recorder"] = recorder_costs(
            model, workdir / "with_recorder.bvh", workdir, QUICK_RECORDER_RUNS if quick else RECORDER_RUNS
        )
    report["load_average_end"] = list(os.getloadavg())
    return report


def format_end_to_end(report: dict[str, Any]) -> str:
    """The end-to-end report as `gesturecast bench --skeleton` prints it."""
    m, rec = report["model"], report["recorder"]
    first = report["with_recorder"]
    lines = [
        f"model: config {m['config']} ({m['weights']} weights) on the {report['skeleton']} skeleton: "
        f"{m['joints']} joints kept, {m['full_joints']} recorded, pose dim {m['pose_dim']}; "
        f"audio: {report['wav']}",
        f"gesturecast stream --fast, {first['frames']} frames ({first['audio_s']:.1f} s of audio), a fresh process "
        f"each, the median of {first['runs']} alternating runs; load average "
        f"{report['load_average_start'][0]:.2f} at start, {report['load_average_end'][0]:.2f} at end",
        "",
        f"  {'':<46}{'whole command':>28}{'frame loop':>28}",
        f"  {'':<46}{'frames / s':>14}{'s per s audio':>14}{'frames / s':>14}{'s per s audio':>14}",
    ]
    for name, (*_, label) in VARIANTS.items():
        r = report[name]
        lines.append(
            f"  {label:<46}{r['command_fps']:>14.1f}{r['command_s_per_audio_s']:>14.4f}"
            f"{r['loop_fps']:>14.1f}{r['loop_s_per_audio_s']:>14.4f}"
        )
    lines += [
        "",
        f"  {'recorder alone, ms per frame':<34}{rec['amortised_ms']:>16.4f}   (amortised over "
        f"{rec['frames']} frames, median of {rec['runs']})",
        f"  {'recorder add, ms p50 / p99':<34}{rec['add']['p50_ms']:>8.4f} / {rec['add']['p99_ms']:.4f}",
        "note: random (untrained) weights: costs do not depend on the weights' values",
    ]
    return "\n".join(lines)
