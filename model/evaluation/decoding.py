"""Generating the test takes with a model and decoding pose features into what the metrics measure: root-space
joint positions in centimetres, the hands' joint indices, and the style statistics."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.evaluation.metrics import root_space_positions
from gesturecast.model.features.motion_decoding import features_to_motion
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.synth.style import measure_style

HANDS = ("LeftHand", "RightHand")


#: Each stream's choice prior (mean, scale), or None for every stream: the learned prior of its embedding.
Priors = Sequence[tuple[np.ndarray, np.ndarray]] | None


def batch_choices(
    model: PretrainedModel,
    seeds: Sequence[int],
    frames: int,
    embeddings: np.ndarray,
    repeat_every: int | None = None,
    priors: Priors = None,
) -> np.ndarray | None:
    """The choice latents (B, frames, choice_dim) of streams seeded with `seeds` under the style embeddings
    (B, latent) and choice priors, or None (no choice latent); `repeat_every` as in `PretrainedModel.choice_latents`."""
    each = [None] * len(embeddings) if priors is None else list(priors)
    paths = [
        model.choice_latents(seed, frames, embedding, repeat_every, prior)
        for seed, embedding, prior in zip(seeds, embeddings, each)
    ]
    return None if not paths or paths[0] is None else np.stack(paths)


def generate_batch(
    model: PretrainedModel,
    audio: Sequence[np.ndarray],
    embeddings: np.ndarray,
    seeds: Sequence[int] | None = None,
    priors: Priors = None,
) -> list[np.ndarray]:
    """Raw pose features for each (speech features (T_i, 81), embedding) pair, batched (zero-padded at the end,
    which a causal model never sees); row i draws its choices with seeds[i] (default i) from priors[i], as a stream
    would."""
    lengths = [len(a) for a in audio]
    feats = np.zeros((len(audio), max(lengths), model.audio_norm.mean.shape[0]), np.float32)
    for i, a in enumerate(audio):
        feats[i, : len(a)] = model.audio_features(a)
    seeds = range(len(audio)) if seeds is None else seeds
    choices = batch_choices(model, seeds, max(lengths), embeddings, None, priors)
    tensor = torch.from_numpy
    with torch.no_grad():
        choice_tensor = None if choices is None else tensor(choices)
        pred = model.inference_model.generate(
            tensor(feats), tensor(embeddings), tensor(model.initial_pose()), choice_tensor
        )
    return [model.motion_norm.invert(pred[i, :n].double().numpy()) for i, n in enumerate(lengths)]


def unit_scale(model: PretrainedModel) -> float:
    """Factor from skeleton units to centimetres."""
    return 100.0 if model.skeleton.units == "m" else 1.0


def root_positions(model: PretrainedModel, features: np.ndarray) -> np.ndarray:
    """Joint positions (T, J, 3) in cm in each frame's root frame."""
    return root_space_positions(features, model.layout, model.skeleton, model.fps) * unit_scale(model)


def style_statistics(model: PretrainedModel, features: np.ndarray) -> dict[str, float]:
    """measure_style of decoded pose features (the same function for ground truth and generated motion)."""
    return measure_style(features_to_motion(features, model.layout, model.skeleton, model.fps))


def hand_indices(model: PretrainedModel) -> list[int]:
    """Joint indices of the two hands in the model's skeleton."""
    missing = [h for h in HANDS if h not in model.skeleton.names]
    if missing:
        raise GesturecastError(f"the model's skeleton lacks {', '.join(missing)} (evaluation measures the hands)")
    return [model.skeleton.index(h) for h in HANDS]
