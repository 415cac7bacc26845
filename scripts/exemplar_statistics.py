"""Does a real take as style exemplar move the model's motion towards that take? Generates on the take's own speech
twice with `gesturecast generate`, once in a named style and once with the take itself as `--style` (retargeted onto
the model's skeleton when it is on another), reads both outputs back and prints the human-likeness statistics
(gesturecast.model.features.humanlike) of the take and of each output over the same span, with whether the exemplar's
output is closer to the take than the named style's, statistic by statistic.

    python scripts/exemplar_statistics.py                 # the shipped model, the ZEGGS 067 take, against `neutral`
    python scripts/exemplar_statistics.py --model runs/x/model.pt --named calm --take TAKE.bvh --wav TAKE.wav
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import sys
import tempfile
from pathlib import Path

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.audio_io import MODEL_SR, load_audio
from gesturecast.model.features.humanlike import FPS, STATISTICS, energy_pauses, humanlike_statistics
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.geometry.skeleton import Motion, resample
from gesturecast.model.geometry.units import metres_per_unit
from gesturecast.stream.cli import main as gesturecast

TAKE = "067_Speech_2_x_1_0.bvh"


def default_take() -> Path:
    """The ZEGGS 067 take: under $GESTURECAST_TEST_DATA/zeggs, else ../shared/data/zeggs beside the checkout."""
    roots = [Path(os.environ["GESTURECAST_TEST_DATA"])] if os.environ.get("GESTURECAST_TEST_DATA") else []
    roots.append(Path(__file__).resolve().parents[2] / "shared" / "data")
    return next((root / "zeggs" / TAKE for root in roots if (root / "zeggs" / TAKE).is_file()), roots[-1] / TAKE)


def generated(model: str, wav: Path, style: str, out: Path, seed: int) -> Motion:
    """The output of `gesturecast generate --model M --wav W --style S --seed N --out OUT`, read back."""
    argv = ["generate", "--model", model, "--wav", str(wav), "--style", style, "--seed", str(seed), "--out", str(out)]
    with contextlib.redirect_stdout(io.StringIO()):  # its "wrote FILE" names a file about to be deleted
        code = gesturecast(argv)
    if code != 0:
        raise GesturecastError(f"gesturecast generate --style {style} failed (its error is above)")
    return read_bvh(out)


def same_span(motions: dict[str, Motion]) -> dict[str, Motion]:
    """Every take at 30 fps, cut to the shortest one's length."""
    at_fps = {name: m if m.fps == FPS else resample(m, FPS) for name, m in motions.items()}
    frames = min(m.num_frames for m in at_fps.values())
    return {name: Motion(m.skeleton, m.rotations[:frames], m.positions[:frames], FPS) for name, m in at_fps.items()}


def closer(take: float, named: float, exemplar: float) -> str:
    """'yes' when the exemplar's value is nearer the take's than the named style's, 'no' when farther, '=' when as
    near, '-' for NaN."""
    if any(math.isnan(v) for v in (take, named, exemplar)):
        return "-"
    near, far = abs(exemplar - take), abs(named - take)
    return "yes" if near < far else "no" if near > far else "="


def format_table(columns: dict[str, dict[str, float]]) -> str:
    """One row per statistic, one column per take, and the "exemplar closer to the take" column."""
    (take, t), (named, n), (exemplar, e) = columns.items()
    width = max(len(label) for label in STATISTICS.values()) + 2
    names = (take, named, exemplar, "closer")
    lines = [f"{'statistic':<{width}}" + "".join(f"{name:>14}" for name in names)]
    for key, label in STATISTICS.items():
        values = "".join(f"{v[key]:>14.2f}" for v in (t, n, e))
        lines.append(f"{label:<{width}}{values}{closer(t[key], n[key], e[key]):>14}")
    moved = sum(closer(t[k], n[k], e[k]) == "yes" for k in STATISTICS)
    counted = sum(closer(t[k], n[k], e[k]) != "-" for k in STATISTICS)
    lines.append(f"the exemplar moved {moved} of {counted} statistics towards the take")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> str:
    """Generate both outputs, compute the statistics and return the table with its heading."""
    take_path = Path(args.take)
    wav = Path(args.wav) if args.wav else take_path.with_suffix(".wav")
    pauses = energy_pauses(load_audio(wav), MODEL_SR)
    with tempfile.TemporaryDirectory(prefix="gesturecast-exemplar-") as folder:
        motions = same_span(
            {
                take_path.stem: read_bvh(take_path),
                args.named: generated(args.model, wav, args.named, Path(folder) / "named.bvh", args.seed),
                "exemplar": generated(args.model, wav, str(take_path), Path(folder) / "exemplar.bvh", args.seed),
            }
        )
    columns = {
        name: humanlike_statistics(m, pauses, 100.0 * metres_per_unit(m.skeleton.units)) for name, m in motions.items()
    }
    frames = next(iter(motions.values())).num_frames
    heading = (
        f"model {args.model}, speech {wav.name} ({frames / FPS:.1f} s, {len(pauses)} pauses by energy); "
        f"'{args.named}' is the named style, 'exemplar' is --style {take_path.name}"
    )
    return heading + "\n" + format_table(columns)


def main(argv: list[str] | None = None) -> int:
    """Parse the options, print the table; a GesturecastError is one line on stderr and exit code 2."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", default="default", help="checkpoint file, or 'default' for the shipped model")
    parser.add_argument("--take", default=str(default_take()), help="the real take: its mocap (BVH)")
    parser.add_argument("--wav", help="the take's speech (default: the take's path with .wav)")
    parser.add_argument("--named", default="neutral", help="the named style to compare with (default: neutral)")
    parser.add_argument("--seed", type=int, default=0, help="the generation seed of both outputs")
    args = parser.parse_args(argv)
    try:
        print(run(args))
    except GesturecastError as exc:
        print(f"exemplar_statistics: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
