"""The procedural co-speech corpus (`gesturecast synth`)."""

from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
    """Run the command; returns the exit code."""
    from gesturecast.model.synth.corpus import DEFAULT_LISTENING, synthesize_corpus
    from gesturecast.model.synth.statistics import STATISTICS_FILE, format_table

    summary = synthesize_corpus(
        args.out,
        args.minutes,
        seed=args.seed,
        take_seconds=args.take_seconds,
        listening=DEFAULT_LISTENING if args.listening is None else args.listening,
        takes_per_style=args.takes_per_style,
        workers=args.workers,
        overwrite=args.force,
    )
    print(
        f"wrote {summary.takes} takes ({summary.seconds / 60:.1f} min, {summary.words} words, "
        f"{summary.gestures} gestures) to {summary.out_dir} in {summary.elapsed:.0f} s"
    )
    for label, count in summary.styles.items():
        print(f"  {label:<12}{count:>5} takes")
    if summary.statistics:
        print(f"human-likeness statistics per style ({STATISTICS_FILE}):\n{format_table(summary.statistics)}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add this command's parser to the `gesturecast` subcommands."""
    p = sub.add_parser(
        "synth",
        help="write a procedural co-speech corpus (espeak-ng speech + rule-based gestures)",
        description="Writes NAME.bvh + NAME.wav + NAME.json word timings per take (the `folder` layout "
        "of `gesturecast prepare`), styles.json and synth_manifest.json (ground truth).",
    )
    p.add_argument("--out", required=True, help="output folder (written under a temporary name, then renamed)")
    p.add_argument("--minutes", type=float, required=True, help="minutes of speech to write")
    p.add_argument("--seed", type=int, default=0, help="same seed, same bytes")
    p.add_argument("--take-seconds", type=float, default=40.0, help="length of each take")
    p.add_argument(
        "--listening",
        type=float,
        help="share of pauses that are 2-5 s listening silences, when the speaker rests (default 0.15, "
        "synth_corpus.DEFAULT_LISTENING; 0: none, the corpus made before they existed)",
    )
    p.add_argument(
        "--takes-per-style",
        type=int,
        default=1,
        help="consecutive takes that share one sampled style, with different speech (default 1; 2 or more "
        "for a test split, so an exemplar can come from another take of exactly the same style)",
    )
    p.add_argument("--workers", type=int, help="parallel processes (default: up to 2)")
    p.add_argument("--force", action="store_true", help="replace an existing output folder")
    p.set_defaults(handler=run)
