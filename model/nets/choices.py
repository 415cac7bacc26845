"""The choice latent: what the audio cannot tell the generator (which hand, where the gesture goes), as a small
random vector per segment of frames that the generator is conditioned on.

A deterministic regressor trained on many equally good gestures for the same audio learns their average: both
hands halfway up, small and alike. Here, in training, a posterior encoder reads each segment of the target motion
and hands its summary z_k ~ q(z_k | motion) to the generator (a conditional VAE, with a KL term towards N(0, I));
live, z_k is drawn by a seeded generator, so the model picks one of the gestures instead of averaging them. A new z
starts every `segment` frames and is crossfaded in over `blend` frames, in training and live alike, so a change
never snaps the pose.

What the posterior reads from a segment includes its style (a tired take's segments sit elsewhere in z than an
energetic one's), so a draw from N(0, I) mixes the styles. A `ChoicePrior`, fitted after training to the posteriors
of each style (model/training/choice_prior.py), maps the style embedding to where that style's choices lie: live,
z = mean(style) + scale(style) * noise, with the seeded noise ~ N(0, I) that `ChoiceSchedule` draws.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from gesturecast.model.core.errors import GesturecastError


def blend_weight(frame: int | np.ndarray, segment: int, blend: int) -> np.ndarray:
    """Weight of the current segment's latent at `frame` (the rest is the previous one's): rises linearly over the
    first `blend` frames of every segment but the first, and is 1 elsewhere."""
    frame = np.asarray(frame)
    into = frame % segment
    rising = np.minimum(1.0, (into + 1) / max(blend, 1))
    return np.where(frame < segment, 1.0, rising)


def choice_path(latents: Tensor, frames: int, segment: int, blend: int) -> Tensor:
    """Per-frame latents (B, frames, C) from per-segment latents (B, S, C) with S >= ceil(frames / segment)."""
    t = np.arange(frames)
    current = t // segment
    if latents.shape[1] < int(current[-1]) + 1:
        raise GesturecastError(f"{frames} frames need {int(current[-1]) + 1} segment latents, got {latents.shape[1]}")
    weight = torch.from_numpy(blend_weight(t, segment, blend)).to(latents)[None, :, None]
    now = latents[:, torch.from_numpy(current)]
    before = latents[:, torch.from_numpy(np.maximum(current - 1, 0))]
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


class ChoicePrior(nn.Module):
    """p(z | style) = N(mean, scale^2), diagonal: a small MLP from the style embedding. Its last layer starts at zero,
    so an unfitted prior is N(0, I), the prior the generator was trained towards."""

    def __init__(self, latent_dim: int, channels: int, dim: int) -> None:
        super().__init__()
        self.hidden = nn.Linear(latent_dim, channels)
        self.head = nn.Linear(channels, 2 * dim)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    def forward(self, style: Tensor) -> tuple[Tensor, Tensor]:
        """Style embeddings (..., latent) -> (mean, logvar), each (..., dim)."""
        mean, logvar = self.head(F.elu(self.hidden(style))).chunk(2, dim=-1)
        return mean, logvar

    def mean_and_scale(self, style: Tensor) -> tuple[Tensor, Tensor]:
        """The prior's mean and standard deviation (..., dim) for style embeddings (..., latent)."""
        mean, logvar = self(style)
        return mean, (0.5 * logvar).exp()


def prior_latent(mean: Tensor, scale: Tensor, noise: Tensor) -> Tensor:
    """The choice latent mean + scale * noise for standard-normal `noise` (..., dim), broadcast against a style's prior
    (a per-frame noise path keeps its crossfades: the map is affine)."""
    return mean + scale * noise


class ChoiceEncoder(nn.Module):
    """Posterior q(z_k | motion of segment k): two convolutions over the target motion, averaged per segment, a Linear
    to (mu, logvar). Training only: live, z is drawn from the prior."""

    def __init__(self, pose_dim: int, channels: int, dim: int, segment: int) -> None:
        super().__init__()
        self.segment = segment
        self.conv_1 = nn.Conv1d(pose_dim, channels, 5, padding=2)
        self.conv_2 = nn.Conv1d(channels, channels, 5, padding=2)
        self.head = nn.Linear(channels, 2 * dim)

    def forward(self, motion: Tensor) -> tuple[Tensor, Tensor]:
        """Normalised target motion (B, T, D) -> (mu, logvar), each (B, ceil(T / segment), dim)."""
        hidden = F.elu(self.conv_2(F.elu(self.conv_1(motion.transpose(1, 2))))).transpose(1, 2)
        batch, frames, channels = hidden.shape
        count = -(-frames // self.segment)
        padded = F.pad(hidden, (0, 0, 0, count * self.segment - frames))
        sizes = torch.full((count,), float(self.segment), dtype=hidden.dtype, device=hidden.device)
        sizes[-1] = frames - (count - 1) * self.segment
        pooled = padded.reshape(batch, count, self.segment, channels).sum(dim=2) / sizes[None, :, None]
        mu, logvar = self.head(pooled).chunk(2, dim=-1)
        return mu, logvar
