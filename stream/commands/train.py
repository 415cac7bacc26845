"""Training (`gesturecast train`)."""

from __future__ import annotations

import argparse
import os
import sys


def run(args: argparse.Namespace) -> int:
    """Run the command; returns the exit code."""
    from gesturecast.model.core.threads import set_threads
    from gesturecast.model.inference.pretrained import DEFAULT_MODEL, default_model_path
    from gesturecast.model.nets.config import load_config
    from gesturecast.model.training.train import LAST, train, with_overrides
    from gesturecast.stream.commands._options import check_threads

    set_threads(check_threads(args.threads))
    cfg = with_overrides(
        load_config(args.config), log_every=args.log_every, checkpoint_every=args.checkpoint_every, batch=args.batch
    )
    try:
        final = train(
            cfg,
            args.data,
            args.out,
            max_steps=args.max_steps,
            resume=args.resume,
            device=args.device,
            init=default_model_path() if args.init == DEFAULT_MODEL else args.init,
        )
    except KeyboardInterrupt:
        last = os.path.join(args.out, LAST)
        where = f"--resume continues from {last}" if os.path.isfile(last) else "no checkpoint was written yet"
        print(f"gesturecast train: stopped ({where})", file=sys.stderr)
        return 130
    if os.environ.get("RANK", "0") == "0":  # under torchrun only rank 0 writes and reports
        print(f"model written to {final}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add this command's parser to the `gesturecast` subcommands."""
    p = sub.add_parser("train", help="train a model on prepared data")
    p.add_argument("--config", required=True, help="config file or shipped name (paper, small)")
    p.add_argument("--data", required=True, help="folder written by `gesturecast prepare`")
    p.add_argument("--out", required=True, help="run folder: metrics.jsonl, model.pt, last.pt")
    p.add_argument("--max-steps", type=int, help="stop after this many steps (default: the config's train.steps)")
    p.add_argument("--resume", action="store_true", help="continue exactly from OUT/last.pt")
    p.add_argument(
        "--init",
        help="start from the weights of this checkpoint, or 'default' "
        "(fine-tuning: same config's networks, fresh optimiser)",
    )
    p.add_argument("--log-every", type=int, help="override train.log_every")
    p.add_argument("--checkpoint-every", type=int, help="override train.checkpoint_every")
    p.add_argument("--batch", type=int, help="override train.batch")
    p.add_argument("--device", help="torch device (default cpu; under torchrun one GPU per process)")
    p.add_argument("--threads", type=int, default=max(1, os.cpu_count() or 1), help="compute threads (torch and BLAS)")
    p.set_defaults(handler=run)
