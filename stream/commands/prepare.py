"""Data preparation (`gesturecast prepare`)."""

from __future__ import annotations

import argparse
import os


def run(args: argparse.Namespace) -> int:
    """Run the command; returns the exit code."""
    from gesturecast.model.nets.config import load_config
    from gesturecast.model.training.prepare import PrepareOptions, prepare_dataset

    cfg = load_config(args.config)
    options = PrepareOptions(
        max_silence=args.max_silence, min_hand_speed=args.min_hand_speed, mirror=args.mirror, workers=args.workers
    )
    summary = prepare_dataset(args.format, args.src, args.out, cfg.data, options, force=args.force)
    print(f"prepared {args.src} -> {args.out}")
    print(summary.table())
    return 1 if summary.skipped else 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add this command's parser to the `gesturecast` subcommands."""
    p = sub.add_parser(
        "prepare",
        help="turn a mocap + speech dataset into training shards",
        description="Exit code 0: every take prepared; 1: some takes were skipped (listed); "
        "2: nothing usable or bad arguments.",
    )
    p.add_argument("src", help="dataset folder")
    p.add_argument("--format", required=True, choices=("zeggs", "genea", "folder"), help="dataset layout")
    p.add_argument("--out", required=True, help="output folder (written under a temporary name, then renamed)")
    p.add_argument(
        "--config", default="small", help="model config whose [data] section applies (fps, dropped joints, root)"
    )
    p.add_argument(
        "--max-silence",
        type=float,
        default=0.5,
        help="cut silences longer than this (s); inf keeps every pause inside a take",
    )
    p.add_argument(
        "--min-hand-speed", type=float, default=10.0, help="drop segments with slower mean hand speed (cm/s)"
    )
    p.add_argument("--mirror", action="store_true", help="add left-right mirrored copies of every take")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="parallel worker processes")
    p.add_argument("--force", action="store_true", help="replace a non-empty output folder")
    p.set_defaults(handler=run)
