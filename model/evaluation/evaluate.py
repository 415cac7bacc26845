"""Evaluation of a model on a prepared procedural test split (`gesturecast evaluate`), against the known
ground truth of `gesturecast synth`: runs style fidelity, timing, diversity, closed-loop stability, the
style-embedding projection and the real-speech check, and gathers their sections into one report.
See docs/evaluation.md."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.core.progress import Progress
from gesturecast.model.evaluation.decoding import (
    Priors,
    generate_batch,
    hand_indices,
    root_positions,
    style_statistics,
)
from gesturecast.model.evaluation.diversity import diversity
from gesturecast.model.evaluation.humanlike_split import humanlike_split
from gesturecast.model.evaluation.metrics import position_error
from gesturecast.model.evaluation.plots import write_plots
from gesturecast.model.evaluation.real_speech import real_speech_check
from gesturecast.model.evaluation.region import DEFAULT_REGION, parse_region
from gesturecast.model.evaluation.split import EvalTake, check_compatible, choose_exemplars, load_split
from gesturecast.model.evaluation.stability import stability, stability_takes
from gesturecast.model.evaluation.style_fidelity import style_fidelity
from gesturecast.model.evaluation.style_projection import style_projection
from gesturecast.model.evaluation.targets import targets
from gesturecast.model.evaluation.timing import TakeMotion, audio_onsets, timing_metrics
from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.inference.pretrained import PretrainedModel


@dataclass
class EvalOptions:
    """What `evaluate` runs beyond the test split itself."""

    region: str = DEFAULT_REGION
    stability_minutes: float = 60.0
    variations: int = 4
    diversity_takes: int | None = None
    stability_streams: int = 6
    draws: int = 4
    real_speech: Path | None = None
    plots: Path | None = None
    seed: int = 0
    show_progress: bool = False


def mean_of_draws(
    model: PretrainedModel,
    takes: Sequence[EvalTake],
    embeddings: np.ndarray,
    priors: Priors,
    first: list[dict[str, float]],
    draws: int,
) -> list[dict[str, float]]:
    """Each take's style statistics (take i generated with embeddings[i] and priors[i]) averaged over `draws` draws of
    the choices (the first draw's, `first`, then seeds d * len(takes) + i): what the exemplar sets in a stochastic
    model is the expected style, and one 120 s draw scatters around it (a deterministic model's draws are alike)."""
    if draws < 1:
        raise GesturecastError(f"draws must be >= 1, got {draws}")
    rows = [first]
    for d in range(1, draws if model.choice_schedule(0) is not None else 1):
        seeds = [d * len(takes) + i for i in range(len(takes))]
        made = generate_batch(model, [t.audio for t in takes], embeddings, seeds, priors)
        rows.append([style_statistics(model, f) for f in made])
    return [{key: float(np.mean([row[i][key] for row in rows])) for key in first[i]} for i in range(len(takes))]


def evaluate(
    model: PretrainedModel,
    data_dirs: Sequence[str | Path],
    corpus_dirs: Sequence[str | Path],
    options: EvalOptions | None = None,
) -> dict[str, Any]:
    """Run every section on the test split(s) (prepared folder + its synth corpus, in pairs); returns the report."""
    options = options or EvalOptions()
    if len(data_dirs) != len(corpus_dirs) or not data_dirs:
        raise GesturecastError("give one --corpus (the synth folder a split was prepared from) per --data folder")
    region = parse_region(options.region)
    takes: list[EvalTake] = []
    for group, (data_dir, corpus_dir) in enumerate(zip(data_dirs, corpus_dirs)):
        check_compatible(model, data_dir)
        prefix = f"{Path(corpus_dir).name}/" if len(data_dirs) > 1 else ""
        takes += load_split(data_dir, corpus_dir, region, group, prefix)
    exemplars = choose_exemplars(takes)
    distributions = [model.style_distribution(str(t.bvh)) for t in takes]
    priors = [model.choice_prior(str(t.bvh), mu) for t, (mu, _) in zip(takes, distributions)]  # each clip's own
    embeddings, shown = np.stack([distributions[e][0] for e in exemplars]), [priors[e] for e in exemplars]
    generated = generate_batch(model, [t.audio for t in takes], embeddings, priors=shown)
    truth = [t.truth.astype(np.float64) for t in takes]
    truth_statistics = [style_statistics(model, f) for f in truth]
    drawn = [style_statistics(model, f) for f in generated]
    fidelity = style_fidelity(takes, exemplars, truth_statistics, drawn)
    mean_drawn = mean_of_draws(model, takes, embeddings, shown, drawn, options.draws)
    fidelity["draws"] = {
        "draws": options.draws,
        "r_all": {
            a: s["r_all"]
            for a, s in style_fidelity(takes, exemplars, truth_statistics, mean_drawn)["statistics"].items()
        },
    }
    hands = hand_indices(model)
    motions = [
        TakeMotion(root_positions(model, tr), root_positions(model, g), audio_onsets(load_audio(t.wav)))
        for t, tr, g in zip(takes, truth, generated)
    ]
    motions = [TakeMotion(m.truth, m.generated, m.onsets[m.onsets < len(m.truth) / model.fps]) for m in motions]
    inside = [m for m, t in zip(motions, takes) if t.in_region]
    errors = [position_error(m.generated, m.truth) for m in motions]
    chosen = list(range(len(takes)))[: options.diversity_takes or len(takes)]
    steady = stability_takes(takes, options.stability_streams)
    report: dict[str, Any] = {
        "model": str(model.path),
        "data": [str(d) for d in data_dirs],
        "corpus": [str(c) for c in corpus_dirs],
        "region": options.region,
        "style_fidelity": fidelity,
        "timing": {
            "all": timing_metrics(motions, hands, model.fps),
            "held_out": timing_metrics(inside, hands, model.fps),
        },
        "diversity": {
            **diversity(
                model,
                [takes[i] for i in chosen],
                [distributions[i] for i in chosen],
                options.variations,
                options.seed,
                [priors[i] for i in chosen],
            ),
            "position_error_vs_truth_cm": float(np.mean(errors)),
        },
        "stability": stability(
            model,
            [t.audio for t in takes],
            np.stack([distributions[i][0] for i in steady]),
            options.stability_minutes,
            Progress(math.ceil(options.stability_minutes), "stability (minutes)") if options.show_progress else None,
            [priors[i] for i in steady],
        ),
        "style_projection": style_projection(takes, distributions),
        "humanlike": humanlike_split(model, truth, generated),
        "real_speech": None,
    }
    if options.real_speech is not None:
        named = {n: model.style_embedding(n) for n in model.styles} or {"exemplar": distributions[0][0]}
        report["real_speech"] = real_speech_check(model, options.real_speech, named)
    report["targets"] = targets(report)
    if options.plots is not None:
        write_plots(report, options.plots)
    return report
