"""Fitting the choice prior p(z | style) once the generator is trained: the style encoder and the choice posterior
stay as they are; their outputs on training windows are collected once, and the prior's MLP is moved by full-batch
Adam to minimise KL(q(z | segment) || p(z | style of the segment's take)). That puts each style's draws where that
style's posteriors lie, and the generator was trained on posterior samples: these are the choices it knows for the
style."""

from __future__ import annotations

from typing import Any

import torch

from gesturecast.model.nets.networks import GestureModel
from gesturecast.model.training.dataset import WindowSampler
from gesturecast.model.training.losses import gaussian_kl

#: Full-batch Adam steps of the fit, and their learning rate (a small MLP on fixed inputs: converged well before).
PRIOR_STEPS = 500
PRIOR_LR = 3e-3
#: Windows drawn per batch while collecting the posteriors.
PRIOR_BATCH = 64
#: Offset of the fit's window sampler seed from the training seed (its own draws; training's sampler state is kept).
PRIOR_SEED_OFFSET = 7919


def collect_posteriors(
    model: GestureModel, sampler: WindowSampler, windows: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(style embedding, posterior mu, posterior logvar) of every segment of `windows` training windows, each row
    one segment: (N, latent), (N, dim), (N, dim)."""
    device = next(model.parameters()).device
    styles, mus, logvars = [], [], []
    with torch.no_grad():
        for start in range(0, windows, PRIOR_BATCH):
            batch = sampler.sample(min(PRIOR_BATCH, windows - start))
            style, _ = model.encode_style(batch["style"].to(device))
            mu, logvar = model.choice_encoder(batch["motion"].to(device))
            styles.append(style[:, None].expand(-1, mu.shape[1], -1).reshape(-1, style.shape[-1]))
            mus.append(mu.reshape(-1, mu.shape[-1]))
            logvars.append(logvar.reshape(-1, logvar.shape[-1]))
    return torch.cat(styles), torch.cat(mus), torch.cat(logvars)


def fit_choice_prior(model: GestureModel, sampler_args: dict[str, Any], windows: int, seed: int) -> float | None:
    """Fit `model.choice_prior` in place to the posteriors of `windows` windows drawn by a WindowSampler made from
    `sampler_args` (all its arguments but the seed) and `seed`; returns the mean KL per segment after the fit, or None
    when the model has no learned prior. The rest of the model is left untouched, in eval mode."""
    prior = model.choice_prior
    if prior is None or model.choice_encoder is None or windows == 0:
        return None
    model.eval()
    style, mu, logvar = collect_posteriors(model, WindowSampler(**sampler_args, seed=seed + PRIOR_SEED_OFFSET), windows)
    optimizer = torch.optim.Adam(prior.parameters(), lr=PRIOR_LR)
    for _ in range(PRIOR_STEPS):
        kl = gaussian_kl(mu, logvar, *prior(style))
        optimizer.zero_grad(set_to_none=True)
        kl.backward()
        optimizer.step()
    with torch.no_grad():
        return float(gaussian_kl(mu, logvar, *prior(style)))
