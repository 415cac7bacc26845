"""How much of the motion in pauses the choice latent's noise makes: generate on takes of a procedural corpus with the
seeded noise scaled by each --scales value (1: as streamed, 0: every choice at its style's prior mean) and print the
speech/pause wrist-speed ratio, the mean wrist speed and the share of short pauses with the hands back to rest,
next to the corpus's own motion for the same speech.

    python scripts/choice_noise_check.py CORPUS [--takes 1 2 4 6] [--scales 1 0.8 0.6 0]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.core.threads import set_threads
from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.features.humanlike import energy_pauses, humanlike_statistics, speech_pause_ratio
from gesturecast.model.features.silence import frame_levels
from gesturecast.model.features.speech_features import SpeechFeatureConfig, speech_features
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.geometry.skeleton import Motion
from gesturecast.model.inference.generate import features_to_full_motion, features_with_choices
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.nets.choice_noise import choice_path, prior_latent


def generate_scaled(model: PretrainedModel, wav: Path, style: str, scale: float, seed: int = 0) -> Motion:
    """The motion `generate` makes for `wav` in `style`, with the choice latent's seeded noise times `scale`."""
    audio, cfg = load_audio(wav), SpeechFeatureConfig(fps=int(model.fps))
    feats = model.audio_features(speech_features(audio, cfg))
    embedding = model.style_embedding(style)
    g = model.config.generator
    schedule = model.choice_schedule(seed)
    if schedule is None:
        raise GesturecastError(f"{model.path}: the model has no choice latent")
    noise = (schedule.segments(feats.shape[0]) * np.float32(scale))[None]
    latents = prior_latent(*model.numpy_model.choice_prior_of(embedding), noise)
    choices = choice_path(latents, feats.shape[0], g.choice_frames, g.choice_blend)[0]
    return features_to_full_motion(
        model, features_with_choices(model, feats, embedding, choices, frame_levels(audio, feats.shape[0], cfg), seed)
    )


def figures(motion: Motion, pauses: list[tuple[float, float]]) -> tuple[float, float, float]:
    """(speech/pause wrist-speed ratio, mean wrist speed cm/s, share of short pauses with the hands dropped)."""
    stats = humanlike_statistics(motion, pauses)
    return speech_pause_ratio(motion, pauses), stats["wrist_speed"], stats["pause_drops"]


def main() -> int:
    """Print one line per take and scale, then the means; a missing corpus is one line and exit code 2."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("corpus", type=Path, help="a folder written by `gesturecast synth`")
    parser.add_argument("--model", default="default")
    parser.add_argument("--takes", type=int, nargs="+", default=[1, 2, 4, 6])
    parser.add_argument("--scales", type=float, nargs="+", default=[1.0, 0.8, 0.6, 0.0])
    args = parser.parse_args()
    set_threads(2)
    try:
        manifest = args.corpus / "synth_manifest.json"
        if not manifest.is_file():
            raise GesturecastError(f"{args.corpus}: no synth_manifest.json (not a `gesturecast synth` folder)")
        takes = json.loads(manifest.read_text())["takes"]
        model = PretrainedModel.load(args.model)
        rows: dict[str, list[tuple[float, float, float]]] = {}
        for index in args.takes:
            name = f"synth_{index:04d}"
            wav, bvh = args.corpus / f"{name}.wav", args.corpus / f"{name}.bvh"
            pauses = energy_pauses(load_audio(wav), 16000)
            style = takes[name]["style_label"]
            runs = [("corpus", read_bvh(bvh))] + [
                (f"noise x{s:g}", generate_scaled(model, wav, style, s)) for s in args.scales
            ]
            for label, motion in runs:
                ratio, speed, drops = figures(motion, pauses)
                rows.setdefault(label, []).append((ratio, speed, drops))
                print(f"{name} {style:9s} {label:10s} ratio {ratio:.2f} speed {speed:5.1f} cm/s drops {drops:.2f}")
    except GesturecastError as exc:
        print(f"choice_noise_check: error: {exc}", file=sys.stderr)
        return 2
    for label, values in rows.items():
        ratio, speed, drops = np.mean(values, axis=0)
        print(f"mean {label:10s} ratio {ratio:.2f} speed {speed:5.1f} cm/s drops {drops:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
