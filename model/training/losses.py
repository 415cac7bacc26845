"""The training objective of the paper's Eq. 2: MAE terms on local and world (FK) poses and their
velocities, finite-difference velocity terms, a facing-direction term, and the annealed KL term; plus
optional profile terms (not in the paper, off by default): speed and acceleration (`motion_profiles`),
place and turn (`pose_profiles`), and how left and right joints move together (`mirror_agreement`).

Local terms compare normalised features, so each is on the scale of one standard deviation. World
terms are in skeleton units divided by the training data's spread of root-space joint positions and
velocities (`WorldScales`, measured by data preparation), which puts them on the same scale; the
config's weights then only express preference."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from gesturecast.model.features.motion_decoding import features_to_world, integrate_root
from gesturecast.model.features.motion_features import FeatureLayout, Normalizer, axis_vector
from gesturecast.model.geometry.mirror import mirror_pairs
from gesturecast.model.geometry.rotations import quat_apply, sixd_to_matrix
from gesturecast.model.geometry.skeleton import Skeleton
from gesturecast.model.nets.choices import ChoiceTerms
from gesturecast.model.nets.config import LossConfig

#: Floor of a joint's turning-speed scale in the turn profile, as a share of the mean over joints (joints that
#: barely turn, such as the toes, would otherwise weigh their noise up without bound).
TURN_SCALE_FLOOR = 0.25


def kl_divergence(mu: Tensor, logvar: Tensor) -> Tensor:
    """KL(N(mu, sigma^2) || N(0, I)) summed over latent dims, averaged over the batch."""
    return (-0.5 * (1.0 + logvar - mu.pow(2) - logvar.exp()).sum(dim=-1)).mean()


def gaussian_kl(mu: Tensor, logvar: Tensor, prior_mu: Tensor, prior_logvar: Tensor) -> Tensor:
    """KL(N(mu, sigma^2) || N(prior_mu, prior_sigma^2)), diagonal, summed over latent dims, averaged over the rest
    (with a zero prior it equals `kl_divergence`)."""
    ratio = (logvar - prior_logvar).exp()
    gap = (mu - prior_mu).pow(2) / prior_logvar.exp()
    return (0.5 * (ratio + gap - 1.0 - (logvar - prior_logvar)).sum(dim=-1)).mean()


def kl_weight(cfg: LossConfig, step: int, weight: float | None = None) -> float:
    """Linear KL cost annealing from 0 to `weight` (default `cfg.kl`) over `cfg.kl_anneal_steps` steps."""
    weight = cfg.kl if weight is None else weight
    if cfg.kl_anneal_steps == 0:
        return weight
    return weight * min(1.0, step / cfg.kl_anneal_steps)


def _mae(a: Tensor, b: Tensor) -> Tensor:
    return (a - b).abs().mean()


def _diff(x: Tensor, fps: float) -> Tensor:
    """Finite differences along time (dim -2 of (B, T, ...) features, or -3 of per-joint arrays)."""
    return (x[:, 1:] - x[:, :-1]) * fps


def motion_profiles(pred_world: Tensor, target_world: Tensor, fps: float) -> tuple[Tensor, Tensor]:
    """MAE between the sorted joint speeds, and between the sorted joint accelerations, of each window
    (world positions (B, T, J, 3) -> per joint, its speeds in increasing order, likewise accelerations):
    how much and how abruptly each joint moves, whenever it does.

    A causal model cannot know when the next gesture starts, and MAE to a pose it cannot time is
    smallest for holding still; the speed profile scores the amount of motion without its timing, so
    holding still is no longer free, and the acceleration profile keeps that motion from being jitter
    (which has speed at little positional cost). The speed profile is the GENEA statistic the
    evaluation reports."""

    def profile(world: Tensor, order: int) -> Tensor:
        change = world
        for _ in range(order):
            change = _diff(change, fps)
        return torch.sqrt(change.square().sum(dim=-1) + 1e-8).sort(dim=1).values

    return (
        _mae(profile(pred_world, 1), profile(target_world, 1)),
        _mae(profile(pred_world, 2), profile(target_world, 2)),
    )


def pose_profiles(
    pred_world: Tensor, target_world: Tensor, pred_turn: Tensor, target_turn: Tensor
) -> tuple[Tensor, Tensor]:
    """MAE between the sorted coordinates of each joint's world position over each window (B, T, J, 3), and
    between the sorted turning speeds of each joint's local rotation (B, T', J): where each joint is held and how
    much it turns, whenever it does.

    These carry the spatial style that the MAE terms average away (a model unsure of a gesture's timing
    shrinks it towards the mean pose, so its reach and gesture space shrink with it) and the head's activity,
    which moves no joint position the speed profile sees (the head is a leaf once its end joints are dropped)."""
    return (
        _mae(pred_world.sort(dim=1).values, target_world.sort(dim=1).values),
        _mae(pred_turn.sort(dim=1).values, target_turn.sort(dim=1).values),
    )


def mirror_agreement(world: Tensor, left: list[int], right: list[int], fps: float, lateral_axis: int = 0) -> Tensor:
    """Per window and left/right joint pair (B, P): the cosine between the left joint's velocity mirrored across the
    lateral axis and the right joint's velocity over the window (world positions (B, T, J, 3)): 1 when the two
    move as mirror images, 0 when independently, -1 in parallel. The synth's `symmetry` statistic is this for the
    hands; per-joint profiles cannot see it."""
    velocity = _diff(world, fps)
    flip = torch.ones(3, dtype=world.dtype, device=world.device)
    flip[lateral_axis] = -1.0
    mirrored, other = velocity[:, :, left] * flip, velocity[:, :, right]
    dot = (mirrored * other).sum(dim=(1, 3))
    norms = torch.sqrt(mirrored.square().sum(dim=(1, 3)) * other.square().sum(dim=(1, 3)) + 1e-8)
    return dot / norms


def turn_speeds(raw: Tensor, layout: FeatureLayout, fps: float) -> Tensor:
    """Turning speed (B, T-1, J) of each joint's local rotation between frames, from the rotations that decoding
    uses (the 6-D features, not the angular-velocity ones a model can predict inconsistently with them):
    |R_t+1 - R_t|_F / sqrt(2) per second, which is 2 sin(angle / 2), the angle for small steps."""
    change = _diff(sixd_to_matrix(layout.joints(raw, layout.rotations)), fps)
    return torch.sqrt(change.square().sum(dim=(-2, -1)) / 2.0 + 1e-8)


@dataclass(frozen=True)
class WorldScales:
    """Mean over joints of the standard deviation of root-space joint positions and velocities."""

    position: float
    velocity: float

    @classmethod
    def from_features(cls, features: np.ndarray, layout: FeatureLayout, skeleton: Skeleton, fps: float) -> WorldScales:
        """Measure the scales on raw features (T, D) of the training data."""
        _, world = features_to_world(features, layout, skeleton, fps, root_space=True)
        velocity = np.diff(world, axis=0) * fps
        return cls(float(world.std(axis=0).mean()), float(velocity.std(axis=0).mean()))


@dataclass
class GestureLoss:
    """Computes every loss term for normalised predictions and targets (B, T, D)."""

    cfg: LossConfig
    layout: FeatureLayout
    skeleton: Skeleton
    normalizer: Normalizer
    scales: WorldScales
    fps: float

    def __post_init__(self) -> None:
        self.forward = torch.tensor(axis_vector(self.layout.forward_axis))
        lay = self.layout
        self.local_vel_dims = np.r_[lay.velocities, lay.root_velocity].tolist()
        self.local_ang_dims = np.r_[lay.angular_velocities, lay.root_angular_velocity].tolist()
        twins = mirror_pairs(self.skeleton.names)
        self.left = [j for j, t in enumerate(twins) if t != j and "Left" in self.skeleton.names[j]]
        self.right = [int(twins[j]) for j in self.left]
        used = {int(np.argmax(np.abs(axis_vector(a)))) for a in (lay.forward_axis, lay.up_axis)}
        self.lateral = ({0, 1, 2} - used).pop()  # the axis left and right mirror across
        # per joint, the data's spread of angular velocity (rad/s, as turn_speeds), floored at a quarter of the
        # mean: every joint's turning counts alike (the head turns far less than the arms, and matters as much)
        spread = lay.joints(self.normalizer.std, lay.angular_velocities).mean(axis=-1)
        self.turn_scale = torch.tensor(np.maximum(spread, TURN_SCALE_FLOOR * spread.mean()))

    def __call__(
        self,
        pred: Tensor,
        target: Tensor,
        mu: Tensor,
        logvar: Tensor,
        step: int,
        choices: ChoiceTerms | None = None,
    ) -> dict[str, Tensor]:
        """All terms by name plus "loss", their weighted sum (the KL weights annealed by `step`); `choices` is the
        choice latent's posterior and prior per segment, when the model has one (the KL goes towards that prior
        with `choice_prior_kl`, towards N(0, I) without)."""
        lay, cfg = self.layout, self.cfg
        terms = {
            "local_pos": _mae(pred[..., lay.positions], target[..., lay.positions]),
            "local_rot": _mae(pred[..., lay.rotations], target[..., lay.rotations]),
            "local_vel": _mae(pred[..., self.local_vel_dims], target[..., self.local_vel_dims]),
            "local_ang_vel": _mae(pred[..., self.local_ang_dims], target[..., self.local_ang_dims]),
        }
        pose_dims = np.r_[lay.positions, lay.rotations].tolist()
        terms["fd_vel"] = (
            _mae(_diff(pred[..., pose_dims], self.fps), _diff(target[..., pose_dims], self.fps)) / self.fps
        )
        pred_raw, target_raw = self.normalizer.invert(pred), self.normalizer.invert(target)
        _, pred_world = features_to_world(pred_raw, lay, self.skeleton, self.fps)
        _, target_world = features_to_world(target_raw, lay, self.skeleton, self.fps)
        terms["world_pos"] = _mae(pred_world, target_world) / self.scales.position
        terms["world_vel"] = _mae(_diff(pred_world, self.fps), _diff(target_world, self.fps)) / self.scales.velocity
        speed, acceleration = motion_profiles(pred_world, target_world, self.fps)
        terms["speed_profile"] = speed / self.scales.velocity
        terms["accel_profile"] = acceleration / (self.scales.velocity * self.fps)
        scale = self.turn_scale.to(pred)
        place, turn = pose_profiles(
            pred_world,
            target_world,
            turn_speeds(pred_raw, lay, self.fps) / scale,
            turn_speeds(target_raw, lay, self.fps) / scale,
        )
        terms["place_profile"] = place / self.scales.position
        terms["turn_profile"] = turn
        terms["mirror_profile"] = (
            _mae(
                mirror_agreement(pred_world, self.left, self.right, self.fps, self.lateral),
                mirror_agreement(target_world, self.left, self.right, self.fps, self.lateral),
            )
            if self.left
            else pred.new_zeros(())
        )
        pred_root, _ = integrate_root(pred_raw, lay, self.fps)
        target_root, _ = integrate_root(target_raw, lay, self.fps)
        forward = self.forward.to(pred.dtype)
        terms["facing"] = _mae(quat_apply(pred_root, forward), quat_apply(target_root, forward))
        terms["kl"] = kl_divergence(mu, logvar)
        if choices is not None:
            terms["choice_kl"] = (
                gaussian_kl(*choices) if cfg.choice_prior_kl else kl_divergence(choices.mu, choices.logvar)
            )
        weights = {name: getattr(cfg, name) for name in terms}
        weights["kl"] = kl_weight(cfg, step)
        weights["choice_kl"] = kl_weight(cfg, step, cfg.choice_kl)
        terms["loss"] = sum(weights[name] * value for name, value in terms.items())
        return terms
