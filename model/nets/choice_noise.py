"""The seeded noise of the choice latent (model/nets/choices.py): one standard-normal draw per segment of frames,
crossfaded into the next over `blend` frames, the same live (`ChoiceSchedule`, frame by frame) and offline
(`choice_path`); a style's prior turns it into the latent (`prior_latent`). Needs no torch.
"""

from __future__ import annotations

import numpy as np

from gesturecast.model.core.arrays import Array, is_torch
from gesturecast.model.core.errors import GesturecastError


def blend_weight(frame: int | np.ndarray, segment: int, blend: int) -> np.ndarray:
    """Weight of the current segment's latent at `frame` (the rest is the previous one's): rises linearly over the
    first `blend` frames of every segment but the first, and is 1 elsewhere."""
    frame = np.asarray(frame)
    into = frame % segment
    rising = np.minimum(1.0, (into + 1) / max(blend, 1))
    return np.where(frame < segment, 1.0, rising)


def choice_path(latents: Array, frames: int, segment: int, blend: int) -> Array:
    """Per-frame latents (B, frames, C) from per-segment latents (B, S, C) with S >= ceil(frames / segment); numpy
    arrays or torch tensors (training's, with gradients)."""
    t = np.arange(frames)
    current = t // segment
    if latents.shape[1] < int(current[-1]) + 1:
        raise GesturecastError(f"{frames} frames need {int(current[-1]) + 1} segment latents, got {latents.shape[1]}")
    weight = blend_weight(t, segment, blend)[None, :, None]
    weight = latents.new_tensor(weight) if is_torch(latents) else weight.astype(latents.dtype)
    now = latents[:, current]
    before = latents[:, np.maximum(current - 1, 0)]
    return before + weight * (now - before)


def _draw(rng: np.random.Generator, dim: int) -> np.ndarray:
    """One segment's noise from N(0, I), in float32 (the one draw both the live and offline sides use)."""
    return rng.standard_normal(dim).astype(np.float32)


class ChoiceSchedule:
    """The live side of the choice latent for one stream: a seeded N(0, I) draw at every segment start, and the
    crossfaded noise of each frame, equal to `choice_path` over the same draws (the style's prior turns it into the
    latent: `GestureModel.choice_latent`)."""

    def __init__(self, dim: int, segment: int, blend: int, seed: int = 0) -> None:
        if segment < 1 or blend < 1:
            raise GesturecastError(f"choice segment and blend must be >= 1, got {segment} and {blend}")
        self.dim, self.segment, self.blend, self.seed = dim, segment, blend, seed
        self.reset()

    def reset(self) -> None:
        """Back to frame 0 with the seed's first draw (a restarted stream repeats its choices)."""
        self._rng = np.random.default_rng(self.seed)
        self._frame = 0
        self._before = self._now = _draw(self._rng, self.dim)
        self.noise = self._now.copy()

    def advance(self) -> bool:
        """Move to the noise of the next frame to step (`noise`, updated in place; frame 0's is the first draw,
        already there after `reset`); True when it changed."""
        frame = self._frame
        self._frame += 1
        if frame > 0 and frame % self.segment == 0:
            self._before, self._now = self._now, _draw(self._rng, self.dim)
        if frame < self.segment or frame % self.segment >= self.blend:
            return False
        weight = float(blend_weight(frame, self.segment, self.blend))
        self.noise[:] = self._before + np.float32(weight) * (self._now - self._before)
        return True

    def segments(self, frames: int) -> np.ndarray:
        """The per-segment draws (S, dim) a fresh schedule makes over `frames` frames (offline generation)."""
        rng = np.random.default_rng(self.seed)
        return np.stack([_draw(rng, self.dim) for _ in range(-(-frames // self.segment))])


def prior_latent(mean: Array, scale: Array, noise: Array) -> Array:
    """The choice latent for standard-normal `noise` (..., dim) under a style's prior, broadcast: mean + scale * noise
    for a diagonal prior (scale (..., dim)), mean + factor @ noise for a full one (scale a factor (dim, dim) of its
    covariance: an exemplar's, model/inference/numpy_choice.py). A per-frame noise path keeps its crossfades: the
    map is affine."""
    if scale.ndim > mean.ndim:
        return mean + noise @ scale.T
    return mean + scale * noise
