"""Print a model config's parameter counts per module (`gesturecast model-info`)."""

from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
    """Run the command; returns the exit code."""
    from gesturecast.model.nets.config import load_config
    from gesturecast.model.nets.networks import GestureModel, parameter_counts

    cfg = load_config(args.config)
    model = GestureModel(cfg, pose_dim=args.pose_dim)
    counts = parameter_counts(model)
    width = max(len(name) for name in counts)
    print(f"config {cfg.name} (pose feature dim {args.pose_dim})")
    for name, count in counts.items():
        print(f"  {name:<{width}}  {count:>12,}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add this command's parser to the `gesturecast` subcommands."""
    p = sub.add_parser("model-info", help="print a model config's parameter counts per module")
    p.add_argument("--config", default="paper", help="config file or shipped name (paper, small, default)")
    p.add_argument(
        "--pose-dim",
        type=int,
        default=366,
        help="pose feature dim (default 366: 24 joints x 15 + 6 root, the ZEGGS body without fingers)",
    )
    p.set_defaults(handler=run)
