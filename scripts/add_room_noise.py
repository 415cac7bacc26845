"""Copy a procedural corpus with room noise under its speech: each take's WAV gets a noise floor of its own
level (RMS uniform in dBFS over --range) and colour (white to strongly low-passed), seeded per take; the
other files are linked. espeak-ng's pauses are nearly digital silence, a microphone's are not, and a model
that only heard the former gestures through a real speaker's pauses.

    python scripts/add_room_noise.py CORPUS --out NOISY [--range -72,-42] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np
import scipy.signal
import soundfile as sf


def room_noise(length: int, level_dbfs: float, smoothing: float, rng: np.random.Generator) -> np.ndarray:
    """Noise of `length` samples at RMS `level_dbfs`: white noise through a one-pole low-pass (0 = white)."""
    noise = scipy.signal.lfilter([1.0], [1.0, -smoothing], rng.standard_normal(length))
    noise -= noise.mean()
    return noise * (10.0 ** (level_dbfs / 20.0) / max(float(np.sqrt(np.mean(noise**2))), 1e-12))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("corpus", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--range", default="-72,-42", help="noise RMS range in dBFS, low,high")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    low, high = (float(v) for v in args.range.split(","))
    args.out.mkdir(parents=True, exist_ok=False)
    for index, path in enumerate(sorted(args.corpus.iterdir())):
        target = args.out / path.name
        if path.suffix.lower() != ".wav":
            os.symlink(path.resolve(), target)
            continue
        rng = np.random.default_rng([args.seed, index])
        audio, rate = sf.read(path, dtype="float64", always_2d=False)
        noisy = audio + room_noise(audio.shape[0], rng.uniform(low, high), rng.choice([0.0, 0.9, 0.99]), rng)
        sf.write(target, np.clip(noisy, -1.0, 1.0), rate, subtype=sf.info(path).subtype)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
