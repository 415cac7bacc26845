"""Benchmark (`gesturecast bench`): per-frame costs, batching, int8/ONNX, launch time, offline speed."""

from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
    """Run the command; returns the exit code."""
    import json
    import sys

    from gesturecast.model.core.atomic import atomic_write
    from gesturecast.model.core.errors import GesturecastError
    from gesturecast.stream.tools.bench.report import format_report
    from gesturecast.stream.tools.bench.run import run_bench
    from gesturecast.stream.tools.bench.settings import BenchSettings

    def progress(text: str) -> None:
        print(f"bench: {text}", file=sys.stderr, flush=True)

    if args.wav is not None and args.skeleton is None:
        raise GesturecastError("bench: --wav is for the end-to-end run of --skeleton")
    if args.skeleton is not None:
        from gesturecast.stream.tools.bench.end_to_end import format_end_to_end, run_end_to_end

        report = run_end_to_end(args.config, args.skeleton, args.quick, args.wav, progress=progress)
        print(format_end_to_end(report), flush=True)
    else:
        settings = BenchSettings.quick_settings() if args.quick else BenchSettings()
        report = run_bench(args.config, settings, progress=progress)
        print(format_report(report), flush=True)
    if args.json:
        with atomic_write(args.json) as stream:
            json.dump(report, stream, indent=1)
            stream.write("\n")
        print(f"wrote {args.json}", flush=True)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add this command's parser to the `gesturecast` subcommands."""
    p = sub.add_parser(
        "bench",
        help="measure streaming costs on one thread (per part, batched, int8, ONNX)",
        description="Per-frame cost split into audio features, speech encoder, generator, decoding, "
        "retargeting and publishing (p50/p99, one thread) for the numpy fp32 (the "
        "default), torch fp32 and int8, and onnxruntime step backends; batched steps for "
        "B = 1..128; whole frames of B avatars; launch to "
        "first pose and RSS; offline generation throughput. A config name gets random "
        "weights (costs do not depend on their values).",
    )
    p.add_argument(
        "--config",
        default="paper",
        help="small, paper or a model config TOML (random weights), or a checkpoint .pt (default: paper)",
    )
    p.add_argument(
        "--skeleton",
        choices=("zeggs",),
        help="instead: the whole `stream --fast` command (WAV in, OSC, VMC, WebSocket, --record) on a "
        "ZEGGS-shaped model with random weights, with and without the recorder, and the recorder alone",
    )
    p.add_argument("--wav", help="with --skeleton: the speech to stream (default: 60 s of synthetic speech)")
    p.add_argument("--json", metavar="OUT", help="also write every figure to this JSON file")
    p.add_argument("--quick", action="store_true", help="few iterations: a smoke test, not figures to report")
    p.set_defaults(handler=run)
