"""Prints the human-likeness statistics of the procedural corpus per style, next to a real take if given.

Either reads a corpus folder written by `gesturecast synth`, or synthesises speech takes and renders each of them
in every requested style (the same speech for every style, so the columns differ by style alone):

    python scripts/corpus_statistics.py --corpus DIR [--reference BVH WAV]
    python scripts/corpus_statistics.py --takes 3 --seconds 60 --seed 1 [--styles neutral calm ...] [--reference ...]
"""

from __future__ import annotations

import argparse
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.synth.motion import synthesize_motion
from gesturecast.model.synth.speech import Speech, sample_voice, synthesize_speech
from gesturecast.model.synth.statistics import corpus_statistics, format_table, statistics_by_label, take_statistics
from gesturecast.model.synth.style import PRESETS, RANDOM_LABEL, preset, sample_style

SR = 16000


def _speech(seed: int, seconds: float) -> Speech:
    """One take's speech, made like the corpus writer makes it (voice and listening silences from the seed)."""
    rng = np.random.default_rng(seed)
    return synthesize_speech(rng, seconds, sample_voice(rng), listening_fraction=0.15)


def synthesised_statistics(
    takes: int, seconds: float, seed: int, styles: list[str], spread: float
) -> dict[str, dict[str, float]]:
    """Mean statistics per style over `takes` speech takes, each rendered in every style."""
    context = multiprocessing.get_context("spawn")
    rows: dict[str, list[dict[str, float]]] = {s: [] for s in styles}
    for k in range(takes):
        with ProcessPoolExecutor(1, mp_context=context) as pool:  # espeak-ng wants a fresh process per take
            speech = pool.submit(_speech, seed * 1000 + k, seconds).result()
        phrases = [(a, b) for a, b, _ in speech.phrases]
        for index, label in enumerate(styles):
            rng = np.random.default_rng([seed, k, index])
            style = sample_style(rng, label, spread) if spread > 0 or label == RANDOM_LABEL else preset(label)
            motion = synthesize_motion(speech.audio, speech.sample_rate, phrases, style, rng)[0]
            rows[label].append(take_statistics(motion, speech.audio, speech.sample_rate))
    return statistics_by_label(rows)


def main() -> None:
    """Parse the arguments, compute, print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--corpus", help="a corpus folder written by gesturecast synth")
    parser.add_argument("--takes", type=int, default=2, help="speech takes to synthesise (without --corpus)")
    parser.add_argument("--seconds", type=float, default=60.0, help="length of each synthesised take")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--styles", nargs="+", default=[*PRESETS, RANDOM_LABEL], help="style labels")
    parser.add_argument("--spread", type=float, default=0.0, help="style spread around the presets (0: exact)")
    parser.add_argument("--reference", nargs=2, metavar=("BVH", "WAV"), help="a real take to add as a column")
    args = parser.parse_args()
    columns = (
        corpus_statistics(args.corpus)
        if args.corpus
        else synthesised_statistics(args.takes, args.seconds, args.seed, args.styles, args.spread)
    )
    if args.reference:
        audio = load_audio(args.reference[1], SR)
        columns["reference"] = take_statistics(read_bvh(args.reference[0]), audio, SR)
    print(format_table(columns))


if __name__ == "__main__":
    main()
