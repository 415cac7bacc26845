"""A training take made at test time: one short `gesturecast synth` take (espeak-ng speech, procedural motion on the
humanoid skeleton, word timings), prepared, and a short training run on it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from gesturecast.model.nets.config import load_config
from gesturecast.model.synth.speech import MISSING_MESSAGE
from helpers.prerequisites import missing

#: The one take of the corpus (`synth` names takes synth_NNNN): about 20 s of speech in three segments.
TAKE = "synth_0000"
#: Its style label (styles.json), the trained model's one named style: the first of the presets `synth` draws.
STYLE = "neutral"
#: The default config's [data]: root Chest; its finger and ...End globs match nothing on the humanoid, so a model
#: trained here keeps all 22 joints, as the shipped default model does (and every shipped skeleton map needs).
DATA_CONFIG = load_config("default").data
TRAIN_STEPS = 30


def synth_corpus(out: Path) -> Path:
    """Write the one-take corpus with the `gesturecast synth` command in its own process; skips (fails under CI)
    when espeak-ng is missing."""
    argv = [
        sys.executable,
        "-m",
        "gesturecast.stream.cli",
        "synth",
        "--out",
        str(out),
        "--minutes",
        "0.3",
        "--take-seconds",
        "20",
        "--listening",
        "0",
        "--seed",
        "0",
        "--workers",
        "1",
    ]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    if done.returncode != 0 and MISSING_MESSAGE in done.stderr:
        missing(f"espeak-ng is missing or unusable, so no training take can be synthesised: {done.stderr.strip()}")
    assert done.returncode == 0, done.stderr[-2000:]
    return out


def prepare_take(corpus: Path, out: Path) -> Path:
    """`prepare --format folder` of the corpus (cut at its word timings) with DATA_CONFIG; returns `out`."""
    from gesturecast.model.training.prepare import PrepareOptions, prepare_dataset

    prepare_dataset("folder", corpus, out, DATA_CONFIG, PrepareOptions(workers=1))
    return out


def train_small(prepared: Path, run: Path, steps: int = TRAIN_STEPS) -> Path:
    """`steps` steps of the default config (the small size with the choice latent; batch 8, loss logged each step,
    checkpoints every 15); returns `run`."""
    import torch

    from gesturecast.model.training.train import train, with_overrides

    torch.set_num_threads(1)
    cfg = with_overrides(load_config("default"), batch=8, log_every=1, checkpoint_every=15, choice_prior_windows=128)
    train(cfg, prepared, run, max_steps=steps)
    return run
