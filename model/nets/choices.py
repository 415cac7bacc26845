"""The choice latent: what the audio cannot tell the generator (which hand, where the gesture goes), as a small
random vector per segment of frames that the generator is conditioned on.

A deterministic regressor trained on many equally good gestures for the same audio learns their average: both
hands halfway up, small and alike. Here, in training, a posterior encoder reads each segment of the target motion
and hands its summary z_k ~ q(z_k | motion) to the generator (a conditional VAE, with a KL term towards N(0, I));
live, z_k is drawn by a seeded generator, so the model picks one of the gestures instead of averaging them. A new z
starts every `segment` frames and is crossfaded in over `blend` frames, in training and live alike, so a change
never snaps the pose.

What the posterior reads from a segment includes its style (a tired take's segments sit elsewhere in z than an
energetic one's), so a draw from N(0, I) mixes the styles. A `ChoicePrior` maps the style embedding to where that
style's choices lie: live, z = mean(style) + scale(style) * noise, with the seeded noise ~ N(0, I) that
`ChoiceSchedule` draws (model/nets/choice_noise.py, which needs no torch). It is trained with the generator (the
choice KL towards it instead of N(0, I), `loss.choice_prior_kl`, which also rewards the style code for predicting
where the choices lie) and fitted once more to the final posteriors when training ends
(model/training/choice_prior.py).

With `generator.hand_choice` the last value of z_k is no latent but the segment's measured hand share
(model/features/hand_share.py): the generator is told which hand moves, and the prior learns how often each does.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from gesturecast.model.features.hand_share import HAND_DIMS, HAND_LOGVAR, segment_hand_share


class ChoiceTerms(NamedTuple):
    """What training's KL of the choice latent reads, per segment (B, S, dim) each: the posterior's mean and log
    variance, and the prior's for the window's style (zeros, N(0, I), when the model has no learned prior)."""

    mu: Tensor
    logvar: Tensor
    prior_mu: Tensor
    prior_logvar: Tensor


class ChoicePrior(nn.Module):
    """p(z | style) = N(mean, scale^2), diagonal: a small MLP from the style embedding. Its last layer starts at zero,
    so an untrained prior is N(0, I)."""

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


class ChoiceEncoder(nn.Module):
    """Posterior q(z_k | motion of segment k): two convolutions over the target motion, averaged per segment, a Linear
    to (mu, logvar). Training only: live, z is drawn from the prior. With `hand`, the last of the `dim` values is not
    learned but measured: the segment's hand share (model/features/hand_share.py), read through the buffers set by
    `read_hands`, with the fixed small log variance HAND_LOGVAR."""

    def __init__(self, pose_dim: int, channels: int, dim: int, segment: int, hand: bool = False) -> None:
        super().__init__()
        self.segment, self.hand = segment, hand
        self.conv_1 = nn.Conv1d(pose_dim, channels, 5, padding=2)
        self.conv_2 = nn.Conv1d(channels, channels, 5, padding=2)
        self.head = nn.Linear(channels, 2 * (dim - hand))
        if hand:
            self.register_buffer("hand_dims", torch.zeros(2, HAND_DIMS, dtype=torch.long))
            self.register_buffer("hand_mean", torch.zeros(2, HAND_DIMS))
            self.register_buffer("hand_std", torch.ones(2, HAND_DIMS))

    def read_hands(self, dims: np.ndarray, mean: np.ndarray, std: np.ndarray) -> None:
        """Set where the hand share is read: feature indices (2, HAND_DIMS) and the normaliser's mean and std there."""
        self.hand_dims.copy_(torch.as_tensor(dims, dtype=torch.long))
        self.hand_mean.copy_(torch.as_tensor(mean, dtype=self.hand_mean.dtype))
        self.hand_std.copy_(torch.as_tensor(std, dtype=self.hand_std.dtype))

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
        if not self.hand:
            return mu, logvar
        share = segment_hand_share(motion, self.hand_dims, self.hand_mean, self.hand_std, self.segment)
        return torch.cat([mu, share[..., None].to(mu.dtype)], -1), F.pad(logvar, (0, 1), value=HAND_LOGVAR)
