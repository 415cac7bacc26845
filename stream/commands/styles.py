"""A model's named styles (`gesturecast styles`)."""

from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
    """Run the command; returns the exit code."""
    from gesturecast.model.inference.pretrained import PretrainedModel

    model = PretrainedModel.load(args.model)
    print(f"{model.path}: {len(model.styles)} named styles")
    for name in model.styles:
        print(f"  {name}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add this command's parser to the `gesturecast` subcommands."""
    p = sub.add_parser("styles", help="list a model's named styles")
    p.add_argument("--model", default="default", help="checkpoint file, or 'default' for the shipped model")
    p.set_defaults(handler=run)
