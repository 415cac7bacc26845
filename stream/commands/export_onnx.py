"""ONNX export of the streaming step (`gesturecast export-onnx`)."""

from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
    """Run the command; returns the exit code."""
    from gesturecast.model.inference.onnx_export import INPUT_NAMES, OUTPUT_NAMES, export_step
    from gesturecast.model.inference.pretrained import PretrainedModel

    path = export_step(PretrainedModel.load(args.model), args.out)
    print(
        f"wrote {path}: inputs {', '.join(INPUT_NAMES)}; outputs {', '.join(OUTPUT_NAMES)} (see docs/performance.md)",
        flush=True,
    )
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add this command's parser to the `gesturecast` subcommands."""
    p = sub.add_parser(
        "export-onnx",
        help="export the per-frame streaming step as ONNX (explicit state tensors)",
        description="One frame of the model with its state as explicit inputs and outputs, a dynamic "
        "batch axis, and the normalisers, layout, skeleton and styles as metadata; for "
        "onnxruntime, Unity Sentis or Unreal NNE.",
    )
    p.add_argument("--model", default="default", help="checkpoint file, or 'default' for the shipped model")
    p.add_argument("--out", required=True, metavar="F.onnx", help="where to write the ONNX file")
    p.set_defaults(handler=run)
