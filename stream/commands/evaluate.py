"""Evaluation (`gesturecast evaluate`): on a procedural test split (`--data`), or against real mocap on its speech
(`--reference-wav`, with `--reference` for the real take)."""

from __future__ import annotations

import argparse
from pathlib import Path

from gesturecast.model.core.errors import GesturecastError
from gesturecast.stream.commands._options import check_seed, check_threads

QUICK_STABILITY_MINUTES = 2.0
QUICK_DIVERSITY_TAKES = 4
QUICK_VARIATIONS = 3
QUICK_DRAWS = 2
#: Options of each mode, as (attribute, flag).
SPLIT_ONLY = (
    ("corpus", "--corpus"),
    ("quick", "--quick"),
    ("stability_minutes", "--stability-minutes"),
    ("variations", "--variations"),
    ("draws", "--draws"),
    ("region", "--region"),
    ("real_speech", "--real-speech"),
)
REFERENCE_ONLY = (("reference", "--reference"), ("reference_words", "--reference-words"), ("style", "--style"))


def _given(args: argparse.Namespace, options: tuple[tuple[str, str], ...]) -> list[str]:
    """The flags among `options` that were given."""
    return [flag for name, flag in options if getattr(args, name) not in (None, False, [])]


def check_mode(args: argparse.Namespace) -> str:
    """'split' or 'reference' by the options given; GesturecastError for neither, both, or the other mode's option."""
    if args.data and args.reference_wav:
        raise GesturecastError(
            "--data (a synth test split) and --reference-wav (real speech) are separate modes: give one of them"
        )
    if args.data or args.reference_wav:
        mode, own, other = (
            ("split", "--data", "--reference-wav") if args.data else ("reference", "--reference-wav", "--data")
        )
        stray = _given(args, REFERENCE_ONLY if args.data else SPLIT_ONLY)
        if stray:
            works = "only works" if len(stray) == 1 else "only work"
            raise GesturecastError(f"{', '.join(stray)} {works} with {other}, not with {own}")
        return mode
    stray = _given(args, REFERENCE_ONLY)
    if stray:
        raise GesturecastError(
            f"{', '.join(stray)} {'needs' if len(stray) == 1 else 'need'} --reference-wav (the take's speech)"
        )
    raise GesturecastError("give --data DIR --corpus SRC (a synth test split) or --reference-wav TAKE.wav")


def run(args: argparse.Namespace) -> int:
    """Run the command; returns the exit code."""
    from gesturecast.model.core.threads import set_threads

    if check_mode(args) == "reference":
        set_threads(check_threads(args.threads))
        return run_reference(args)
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
    if args.draws is not None and args.draws < 1:
        raise GesturecastError(f"--draws must be >= 1, got {args.draws}")
    options = EvalOptions(
        region=args.region or DEFAULT_REGION,
        stability_minutes=minutes,
        variations=args.variations or (QUICK_VARIATIONS if args.quick else 4),
        diversity_takes=QUICK_DIVERSITY_TAKES if args.quick else None,
        draws=args.draws or (QUICK_DRAWS if args.quick else 4),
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


def run_reference(args: argparse.Namespace) -> int:
    """`evaluate --reference-wav`: generate on the take's speech and print the statistics beside the real take's."""
    from gesturecast.model.core.atomic import check_writable
    from gesturecast.model.evaluation.reference import ReferenceOptions, format_reference_table, judge_against_reference
    from gesturecast.model.evaluation.report import write_json
    from gesturecast.model.inference.pretrained import PretrainedModel

    check_seed(args.seed)
    inputs = [args.reference_wav, args.reference, args.reference_words]
    if args.json:
        check_writable(args.json, inputs=inputs)
    options = ReferenceOptions(
        wav=Path(args.reference_wav),
        reference=Path(args.reference) if args.reference else None,
        words=Path(args.reference_words) if args.reference_words else None,
        styles=tuple(args.style or ()),
        seed=args.seed,
        plots=Path(args.plots) if args.plots else None,
    )
    judged = judge_against_reference(PretrainedModel.load(args.model), options)
    print(format_reference_table(judged.report))
    if args.json:
        write_json(judged.report, args.json)
        print(f"wrote {args.json}")
    for path in judged.report.get("plots", []):
        print(f"wrote {path}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add this command's parser to the `gesturecast` subcommands."""
    p = sub.add_parser(
        "evaluate",
        help="measure a model on a synth test split, or against real mocap on its speech",
        description="With --data: generates every take of a prepared `gesturecast synth` test split from its "
        "speech, with an exemplar from another take of the same style, and compares with the known ground truth. "
        "With --reference-wav: generates on that speech in each style and prints human-likeness statistics beside "
        "those of the real take (--reference). The two modes are exclusive (see docs/evaluation.md).",
    )
    p.add_argument("--model", default="default", help="checkpoint file, or 'default' for the shipped model")
    p.add_argument(
        "--data",
        action="append",
        metavar="DIR",
        help="split mode: a prepared test split (`gesturecast prepare --format folder`); repeatable",
    )
    p.add_argument(
        "--corpus",
        action="append",
        metavar="SRC",
        help="the synth corpus folder the --data split was prepared from (its style vectors, WAVs and "
        "BVH exemplars); one per --data, in the same order",
    )
    p.add_argument(
        "--reference-wav",
        metavar="TAKE.wav",
        help="reference mode: the speech of a real take; the model generates on it in every style asked",
    )
    p.add_argument("--reference", metavar="TAKE.bvh", help="reference mode: the real take's mocap (any skeleton)")
    p.add_argument(
        "--reference-words",
        metavar="WORDS",
        help="reference mode: word timings (.TextGrid, .tsv, .json); pauses are the gaps between words "
        "(default: pauses found in the speech's energy)",
    )
    p.add_argument(
        "--style",
        action="append",
        metavar="S",
        help="reference mode: a style name of the model or a BVH clip; repeatable (default: every named style)",
    )
    p.add_argument("--json", metavar="OUT", help="write the full report as JSON")
    p.add_argument(
        "--plots",
        metavar="DIR",
        help="write PNG plots into this folder (reference mode: a contact sheet and wrist traces)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"short checks: {QUICK_STABILITY_MINUTES:g} min stability, diversity on "
        f"{QUICK_DIVERSITY_TAKES} takes x {QUICK_VARIATIONS} samples, {QUICK_DRAWS} draws",
    )
    p.add_argument("--stability-minutes", type=float, help="closed-loop stepping length (default 60; --quick 2)")
    p.add_argument("--variations", type=int, help="style samples per take for diversity (default 4; --quick 3)")
    p.add_argument(
        "--draws",
        type=int,
        help="draws of the choices per take whose style statistics are averaged for the style fidelity of the "
        f"mean draw (default 4; --quick {QUICK_DRAWS})",
    )
    p.add_argument(
        "--region", help="the style region held out of training, reported separately (default height>0.7,extent<0.4)"
    )
    p.add_argument("--real-speech", metavar="DIR", help="also check hand speed speaking vs pauses on these WAVs")
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the diversity style samples (reference mode: of the generation)"
    )
    p.add_argument("--threads", type=int, default=1, help="compute threads (torch and BLAS)")
    p.set_defaults(handler=run)
