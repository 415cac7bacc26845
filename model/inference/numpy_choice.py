"""An exemplar's own choices, in numpy: the choice posterior read over a BVH exemplar clip, and the choice prior
fitted to it, so that a stream styled by a clip draws the kinds of choices that clip makes (which hand, how high,
how wide) instead of those the style embedding alone predicts.

`NumpyChoiceEncoder` is `ChoiceEncoder.forward` (model/nets/choices.py) on a checkpoint's weights: two same-padded
convolutions with ELU, a mean per segment of `choice_frames`, a Linear to (mu, logvar); tests/model/inference/
test_numpy_choice.py holds it to torch's. `clip_choice_prior` fits one Gaussian with a full covariance to the clip's
segments (the moments of their mixture: which choices go together, such as both hands up in a mirrored gesture, is
kept), mixed with the learned prior while the clip is too short to say much; a clip whose motion lies outside the
training motion's keeps the learned prior (`share_outside`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.hand_share import HAND_DIMS, HAND_LOGVAR, segment_hand_share
from gesturecast.model.inference.numpy_step import CheckedWeights, elu
from gesturecast.model.inference.numpy_style import same_conv
from gesturecast.model.nets.config import ModelConfig

#: ChoiceEncoder's convolution kernel.
KERNEL = 5
#: Segments a clip needs for its own prior alone; a shorter clip's fit is mixed with the learned prior in proportion.
FULL_PRIOR_SEGMENTS = 4
#: Frames of a clip the posterior reads (two minutes at 30 fps): the more of the exemplar, the better its choices'
#: spread is known; the bound keeps a long clip's encoding at launch short.
MAX_CLIP_FRAMES = 3600
#: Added to the fitted covariance's diagonal before its Cholesky factor (a clip whose segments all agree).
JITTER = 1e-6
#: What the posterior reads of a clip is clamped to this many of the training motion's standard deviations.
CLIP_Z = 4.0
#: A clip with more of its values than this beyond CLIP_Z (in the dimensions that varied in training) moves where the
#: training motion never did (a real take retargeted onto a model trained on the procedural corpus: a third of its
#: values): the posterior's reading of it is not to be trusted, and its choices are drawn from the learned prior.
MAX_OUTSIDE = 0.02


class NumpyChoiceEncoder:
    """The choice posterior q(z_k | motion of segment k) of a checkpoint with a choice latent, in numpy."""

    def __init__(self, weights: Mapping[str, np.ndarray], config: ModelConfig, pose_dim: int) -> None:
        g = config.generator
        if g.choice_dim < 1:
            raise GesturecastError(f"config '{config.name}' has no choice latent")
        take = CheckedWeights(weights, config.name).take
        self.pose_dim, self.segment = pose_dim, g.choice_frames
        channels = g.choice_channels
        self.convs = [
            (
                take(f"choice_encoder.conv_{i}.weight", channels, channels_in, KERNEL, transpose=True),
                take(f"choice_encoder.conv_{i}.bias", channels),
            )
            for i, channels_in in ((1, pose_dim), (2, channels))
        ]
        self.learned = g.choice_dim - g.hand_choice
        self.head = (
            take("choice_encoder.head.weight", 2 * self.learned, channels, transpose=True),
            take("choice_encoder.head.bias", 2 * self.learned),
        )
        self.hands = (
            (
                take("choice_encoder.hand_dims", 2, HAND_DIMS).astype(np.int64),
                take("choice_encoder.hand_mean", 2, HAND_DIMS),
                take("choice_encoder.hand_std", 2, HAND_DIMS),
            )
            if g.hand_choice
            else None
        )

    def encode(self, clip: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised motion features (M, pose_dim) -> (mu, logvar), each (ceil(M / segment), dim) float32."""
        clip = np.asarray(clip, dtype=np.float32)
        if clip.ndim != 2 or clip.shape[1] != self.pose_dim or clip.shape[0] < 1:
            raise GesturecastError(
                f"choice clip features must have shape (frames>=1, {self.pose_dim}), got {tuple(clip.shape)}"
            )
        hidden = clip
        for weight_t, bias in self.convs:
            hidden = elu(same_conv(hidden, weight_t, bias, KERNEL))
        frames = hidden.shape[0]
        count = -(-frames // self.segment)
        padded = np.zeros((count * self.segment, hidden.shape[1]), np.float32)
        padded[:frames] = hidden
        sizes = np.full(count, float(self.segment), np.float32)
        sizes[-1] = frames - (count - 1) * self.segment
        pooled = padded.reshape(count, self.segment, -1).sum(axis=1) / sizes[:, None]
        out = pooled @ self.head[0] + self.head[1]
        mu, logvar = out[:, : self.learned], out[:, self.learned :]
        if self.hands is None:
            return mu.copy(), logvar.copy()
        share = segment_hand_share(clip, *self.hands, self.segment).astype(np.float32)
        return np.concatenate([mu, share[:, None]], 1), np.pad(logvar, ((0, 0), (0, 1)), constant_values=HAND_LOGVAR)


def share_outside(clip: np.ndarray, constant: np.ndarray) -> float:
    """The share of a normalised clip's (M, D) values beyond +-CLIP_Z in the dimensions that were not `constant` (D,)
    bool in the training motion."""
    varied = np.abs(np.asarray(clip)[:, ~constant])
    return float((varied > CLIP_Z).mean()) if varied.size else 0.0


def posterior_input(clip: np.ndarray, constant: np.ndarray) -> np.ndarray:
    """A normalised clip (M, D) as the choice posterior reads it: the dimensions that were `constant` (D,) bool in
    the training motion (their std at the normaliser's floor: the posterior saw only their mean) at 0, the rest
    clamped to +-CLIP_Z."""
    return np.where(constant, np.float32(0.0), np.clip(clip, -CLIP_Z, CLIP_Z)).astype(np.float32)


def clip_choice_prior(
    mu: np.ndarray, logvar: np.ndarray, learned: tuple[np.ndarray, np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """The choice prior (mean (dim,), factor (dim, dim), lower-triangular) float32 of a clip whose segments' posteriors
    are (mu, logvar) (S, dim): the mean of their mixture and the Cholesky factor of its covariance (the spread of each
    segment plus that between segments), mixed with the `learned` diagonal prior's (mean, scale) by weight
    1 - S / FULL_PRIOR_SEGMENTS while S is smaller."""
    mu, var = np.asarray(mu, np.float64), np.exp(np.asarray(logvar, np.float64))
    mean = mu.mean(axis=0)
    centred = mu - mean
    covariance = np.diag(var.mean(axis=0)) + centred.T @ centred / mu.shape[0]
    factor = np.linalg.cholesky(covariance + JITTER * np.eye(mean.shape[0]))
    weight = min(1.0, mu.shape[0] / FULL_PRIOR_SEGMENTS)
    learned_mean, learned_scale = (np.asarray(v, np.float64) for v in learned)
    return (
        (weight * mean + (1.0 - weight) * learned_mean).astype(np.float32),
        (weight * factor + (1.0 - weight) * np.diag(learned_scale)).astype(np.float32),
    )
