"""Evaluation on a procedural test split (`gesturecast evaluate`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from gesturecast.model.core.errors import GesturecastError

QUICK_STABILITY_MINUTES = 2.0
QUICK_DIVERSITY_TAKES = 4
QUICK_VARIATIONS = 3


def run(args: argparse.Namespace) -> int:
    """Run the command; returns the exit code."""
    from gesturecast.model.core.threads import set_threads
    from gesturecast.model.evaluation.evaluate import EvalOptions, evaluate
    from gesturecast.model.evaluation.region import DEFAULT_REGION
    from gesturecast.model.evaluation.report import format_table, write_json
    from gesturecast.model.inference.pretrained import PretrainedModel

    set_threads(args.threads)
    corpus = args.corpus or []
    if len(corpus) != len(args.data):
        raise GesturecastError(
            f"give one --corpus per --data (the synth folder each split was prepared from); "
            f"got {len(args.data)} --data and {len(corpus)} --corpus"
        )
    minutes = (
        args.stability_minutes
        if args.stability_minutes is not None
        else (QUICK_STABILITY_MINUTES if args.quick else 60.0)
    )
    if not minutes > 0 or args.variations is not None and args.variations < 2:
        raise GesturecastError("--stability-minutes must be > 0 and --variations >= 2")
    options = EvalOptions(
        region=args.region or DEFAULT_REGION,
        stability_minutes=minutes,
        variations=args.variations or (QUICK_VARIATIONS if args.quick else 4),
        diversity_takes=QUICK_DIVERSITY_TAKES if args.quick else None,
        real_speech=Path(args.real_speech) if args.real_speech else None,
        plots=Path(args.plots) if args.plots else None,
        seed=args.seed,
        show_progress=True,
    )
    report = evaluate(PretrainedModel.load(args.model), args.data, corpus, options)
    print(format_table(report))
    if args.json:
        write_json(report, args.json)
        print(f"wrote {args.json}")
    if args.plots:
        print(f"wrote plots to {args.plots}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add this command's parser to the `gesturecast` subcommands."""
    p = sub.add_parser(
        "evaluate",
        help="measure style fidelity, timing, diversity and stability on a synth test split",
        description="Generates every take of a prepared `gesturecast synth` test split from its speech, "
        "with an exemplar from another take of the same style, and compares with the "
        "known ground truth (see docs/evaluation.md).",
    )
    p.add_argument("--model", default="default", help="checkpoint file, or 'default' for the shipped model")
    p.add_argument(
        "--data",
        action="append",
        required=True,
        metavar="DIR",
        help="a prepared test split (`gesturecast prepare --format folder`); repeatable",
    )
    p.add_argument(
        "--corpus",
        action="append",
        metavar="SRC",
        help="the synth corpus folder the --data split was prepared from (its style vectors, WAVs and "
        "BVH exemplars); one per --data, in the same order",
    )
    p.add_argument("--json", metavar="OUT", help="write the full report as JSON")
    p.add_argument("--plots", metavar="DIR", help="write PNG plots into this folder")
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"short checks: {QUICK_STABILITY_MINUTES:g} min stability, diversity on "
        f"{QUICK_DIVERSITY_TAKES} takes x {QUICK_VARIATIONS} samples",
    )
    p.add_argument("--stability-minutes", type=float, help="closed-loop stepping length (default 60; --quick 2)")
    p.add_argument("--variations", type=int, help="style samples per take for diversity (default 4; --quick 3)")
    p.add_argument(
        "--region", help="the style region held out of training, reported separately (default height>0.7,extent<0.4)"
    )
    p.add_argument("--real-speech", metavar="DIR", help="also check hand speed speaking vs pauses on these WAVs")
    p.add_argument("--seed", type=int, default=0, help="seed of the diversity style samples")
    p.add_argument("--threads", type=int, default=1, help="compute threads (torch and BLAS)")
    p.set_defaults(handler=run)
