"""Offline generation (`gesturecast generate`)."""

from __future__ import annotations

import argparse

from gesturecast.model.core.errors import GesturecastError
from gesturecast.stream.commands._options import check_seed


def blend_pairs(items: list[str]) -> list[tuple[str, float]]:
    """Parse repeated `--blend STYLE:WEIGHT` options."""
    pairs = []
    for item in items:
        name, _, weight = item.rpartition(":")
        try:
            pairs.append((name, float(weight)))
        except ValueError:
            name = ""
        if not name:
            raise GesturecastError(f"--blend {item!r}: expected STYLE:WEIGHT, e.g. calm:0.3")
    return pairs


def run(args: argparse.Namespace) -> int:
    """Run the command; returns the exit code."""
    from gesturecast.model.core.threads import set_threads
    from gesturecast.model.inference.generate import generate_files
    from gesturecast.model.inference.pretrained import PretrainedModel

    set_threads(1)
    if args.variations < 1:
        raise GesturecastError("--variations must be >= 1")
    check_seed(args.seed, args.variations)
    model = PretrainedModel.load(args.model)
    style = args.style or next(iter(model.styles), None)
    if style is None:
        raise GesturecastError(f"{args.model} has no named styles: give --style CLIP.bvh")
    paths = generate_files(
        model,
        args.wav,
        style,
        args.out,
        seed=args.seed,
        variations=args.variations,
        temperature=args.temperature,
        blend=blend_pairs(args.blend),
    )
    for path in paths:
        print(f"wrote {path}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add this command's parser to the `gesturecast` subcommands."""
    p = sub.add_parser("generate", help="generate a BVH from a speech file (offline)")
    p.add_argument("--model", default="default", help="checkpoint file, or 'default' for the shipped model")
    p.add_argument("--wav", required=True, help="speech audio (WAV/FLAC, any rate, mono or multi-channel)")
    p.add_argument("--style", help="a BVH exemplar clip or a style name stored in the model (default: its first)")
    p.add_argument("--out", required=True, help="output BVH (with --variations K: OUT_01.bvh ... OUT_K.bvh)")
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the gesture choices (variation i: seed + i) and style samples"
    )
    p.add_argument("--variations", type=int, default=1, help="write K files with different style samples")
    p.add_argument("--temperature", type=float, default=1.0, help="scales the style's sigma when sampling variations")
    p.add_argument(
        "--blend", action="append", default=[], metavar="STYLE:W", help="blend in another style with weight W"
    )
    p.set_defaults(handler=run)
