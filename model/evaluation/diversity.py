"""Diversity: how far apart several style samples of one exemplar move the body on the same speech."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from gesturecast.model.evaluation.decoding import Priors, generate_batch, root_positions
from gesturecast.model.evaluation.metrics import pairwise_spread
from gesturecast.model.evaluation.split import EvalTake
from gesturecast.model.inference.pretrained import PretrainedModel, sample_style


def diversity(
    model: PretrainedModel,
    takes: Sequence[EvalTake],
    distributions: Sequence[tuple[np.ndarray, np.ndarray]],
    variations: int,
    seed: int = 0,
    priors: Priors = None,
) -> dict[str, Any]:
    """Spread between `variations` style samples (temperature 1, seeds seed..seed+V-1) of each take's own exemplar
    (with its choice prior, priors[i]) on its speech: mean pairwise joint distance (cm) per take, averaged."""
    embeddings = np.stack(
        [sample_style(mu, logvar, seed + v, 1.0) for mu, logvar in distributions for v in range(variations)]
    )
    audio = [t.audio for t in takes for _ in range(variations)]
    repeated = None if priors is None else [p for p in priors for _ in range(variations)]
    features = generate_batch(model, audio, embeddings, priors=repeated)
    spreads = [
        pairwise_spread(np.stack([root_positions(model, f) for f in features[i * variations : (i + 1) * variations]]))
        for i in range(len(takes))
    ]
    sigma = float(np.stack([np.exp(0.5 * lv) for _, lv in distributions]).mean())
    mus = np.stack([mu for mu, _ in distributions])
    mu_spread = float(mus.std(axis=0, ddof=1).mean()) if len(distributions) > 1 else math.nan
    return {
        "takes": len(takes),
        "variations": variations,
        "pairwise_cm": float(np.mean(spreads)),
        "per_take_cm": [float(s) for s in spreads],
        "posterior_sigma_mean": sigma,
        "exemplar_mu_spread_mean": mu_spread,
    }
