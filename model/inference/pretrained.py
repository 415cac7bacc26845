"""A trained model as a checkpoint gives it back: the networks in eval mode plus everything needed to
turn audio into poses on the model's skeleton (normalisers, feature layout, skeletons, named styles)."""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.features.motion_features import FeatureLayout, Normalizer, motion_to_features
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.geometry.clip_retarget import retarget_clip
from gesturecast.model.geometry.skeleton import Skeleton, resample, select_joints
from gesturecast.model.inference.numpy_choice import (
    MAX_CLIP_FRAMES,
    MAX_OUTSIDE,
    NumpyChoiceEncoder,
    clip_choice_prior,
    posterior_input,
    share_outside,
)
from gesturecast.model.inference.numpy_step import NumpyStepModel
from gesturecast.model.inference.numpy_style import NumpyStyleEncoder
from gesturecast.model.nets.checkpoint import load_checkpoint
from gesturecast.model.nets.choice_noise import ChoiceSchedule, choice_path, prior_latent
from gesturecast.model.nets.config import ModelConfig

if TYPE_CHECKING:
    from gesturecast.model.nets.networks import GestureModel

DEFAULT_MODEL = "default"
#: Style temperatures beyond this scale sigma to no use (the WebSocket variation control has the same bound).
MAX_TEMPERATURE = 10.0
#: A style vector's mu beyond this (its prior is N(0, 1)) or a logvar outside this range is not a trained model's.
MAX_STYLE_MU, LOGVAR_RANGE = 100.0, (-40.0, 10.0)
#: A style clip's normalised features beyond this many standard deviations are absurd (positions of 1e300 cm...).
MAX_STYLE_Z = 1e6
#: Frames of an exemplar the style encoder reads.
STYLE_CLIP_FRAMES = 512


def asset_path(name: str) -> Path:
    """A file shipped in the package's assets folder (the default model, the demo speech)."""
    return Path(str(files("gesturecast.model") / "assets" / name))


def default_model_path() -> Path:
    """The checkpoint shipped inside the package (`--model default`)."""
    return asset_path("default.pt")


def style_vector_problem(mu: np.ndarray, logvar: np.ndarray) -> str | None:
    """What makes a style's (mu, logvar) unusable (non-finite, or beyond MAX_STYLE_MU / LOGVAR_RANGE), or None."""
    if not (np.isfinite(mu).all() and np.isfinite(logvar).all()):
        return "mu or logvar holds NaN or infinite values"
    low, high = LOGVAR_RANGE
    if float(np.abs(mu).max()) > MAX_STYLE_MU or not low <= float(logvar.min()) <= float(logvar.max()) <= high:
        return f"mu beyond +-{MAX_STYLE_MU:g} or logvar outside {low:g}..{high:g}: not a trained style"
    return None


def sample_style(mu: np.ndarray, logvar: np.ndarray, seed: int | None, temperature: float) -> np.ndarray:
    """A style sample mu + temperature * sigma * eps, eps ~ N(0, I) drawn with `seed` (float32; the inference twin of
    training's StyleEncoder.sample, drawn by numpy so that streams need no torch)."""
    eps = np.random.default_rng(seed).standard_normal(mu.shape).astype(np.float32)
    return mu + np.float32(temperature) * np.exp(np.float32(0.5) * logvar) * eps


def _float32(values: object) -> np.ndarray:
    """`values` as float32; one beyond float32's range becomes inf, quietly, for the checks that refuse it."""
    with np.errstate(over="ignore"):
        return np.asarray(values, dtype=np.float32)


@dataclass
class PretrainedModel:
    """Networks and their data conventions, read from one checkpoint. The live path needs only numpy (`numpy_model`,
    `style_encoder`); the torch networks (`model`: offline generation, int8, ONNX, training) are built on first use."""

    path: Path
    config: ModelConfig
    weights: dict[str, np.ndarray]  # the checkpoint's state dict
    skeleton: Skeleton
    full_skeleton: Skeleton
    layout: FeatureLayout
    audio_norm: Normalizer
    motion_norm: Normalizer
    styles: dict[str, tuple[np.ndarray, np.ndarray]]  # (mu, logvar) float32, by name
    fps: float
    rest_pose: np.ndarray  # (D,) float32, normalised; zeros (the mean pose) for checkpoints made before it was stored
    numpy_model: NumpyStepModel  # the live networks in numpy (numpy_step.py): what streams step by default
    clips: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # encoded style clips, by name
    clip_priors: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # their choice priors
    networks: GestureModel | None = field(default=None, repr=False)  # the torch networks, once `model` built them

    @classmethod
    def load(cls, path: str | Path = DEFAULT_MODEL) -> PretrainedModel:
        """Load a checkpoint file, or the shipped default for "default"; errors name the file."""
        path = default_model_path() if str(path) == DEFAULT_MODEL else Path(path)
        if str(path) == str(default_model_path()) and not path.is_file():
            raise InputFileError(
                path,
                "the default model is not part of this build; train one with "
                "scripts/make_default_model.sh or pass --model CKPT",
            )
        content = load_checkpoint(path)
        try:
            config = ModelConfig.from_dict(content["config"])
            data = content["data"]
            layout = FeatureLayout.from_dict(data["layout"])
            if int(content["pose_dim"]) != layout.dim:
                raise GesturecastError("feature layout does not match the networks")
            weights = dict(content["state_dict"])
            loaded = cls(
                path,
                config,
                weights,
                Skeleton.from_dict(content["skeleton"]),
                Skeleton.from_dict(data["full_skeleton"]),
                layout,
                Normalizer.from_dict(content["normalizers"]["audio"]),
                Normalizer.from_dict(content["normalizers"]["motion"]),
                {name: (_float32(v["mu"]), _float32(v["logvar"])) for name, v in content["styles"].items()},
                float(data["fps"]),
                _float32(data.get("rest_pose", [0.0] * layout.dim)),
                NumpyStepModel(weights, config, layout.dim),  # checks the live weights' shapes against the config
            )
        except (GesturecastError, RuntimeError, KeyError, TypeError, ValueError) as exc:
            raise InputFileError(path, f"inconsistent checkpoint: {str(exc).splitlines()[0]}") from None
        if loaded.skeleton.num_joints != layout.num_joints or loaded.rest_pose.shape != (layout.dim,):
            raise InputFileError(path, "inconsistent checkpoint: feature layout does not match the networks")
        for name, (mu, logvar) in loaded.styles.items():
            problem = style_vector_problem(mu, logvar)
            if problem is not None:
                raise InputFileError(path, f"checkpoint style {name!r}: {problem}")
        return loaded

    @property
    def pose_dim(self) -> int:
        """Size of a frame's pose features."""
        return self.layout.dim

    @property
    def model(self) -> GestureModel:
        """The torch networks in eval mode, built from `weights` on first use (this imports torch); an error names
        the checkpoint when its weights do not fit its config."""
        if self.networks is None:
            from gesturecast.model.inference.torch_step import build_model

            try:
                self.networks = build_model(self.config, self.pose_dim, self.weights)
            except GesturecastError as exc:
                raise InputFileError(self.path, f"inconsistent checkpoint: {exc}") from None
        return self.networks

    @functools.cached_property
    def inference_model(self) -> GestureModel:
        """The torch networks as fp32 inference runs them (generator weights pre-transposed: model/inference/
        packed.py), built on first use; offline generation and evaluation step this one."""
        from gesturecast.model.inference.packed import pack_model

        return pack_model(self.model)

    def style_distribution(self, style: str) -> tuple[np.ndarray, np.ndarray]:
        """(mu, logvar) of a style: a name stored in the checkpoint, a clip already encoded (`add_style_clip`),
        or a BVH exemplar clip (read and encoded once, then kept under that path)."""
        if style in self.styles:
            return self.styles[style]
        if style in self.clips:
            return self.clips[style]
        path = Path(style)
        if path.suffix.lower() != ".bvh":
            known = ", ".join(sorted(self.styles)) or "none"
            raise GesturecastError(f"unknown style {style!r}: give a .bvh clip or one of the model's styles ({known})")
        return self.add_style_clip(style, path)

    @functools.cached_property
    def style_encoder(self) -> NumpyStyleEncoder:
        """The style encoder in numpy (model/inference/numpy_style.py), built on the first clip; an error names the
        checkpoint when its weights do not fit its config."""
        try:
            return NumpyStyleEncoder(self.weights, self.config, self.pose_dim)
        except GesturecastError as exc:
            raise InputFileError(self.path, f"inconsistent checkpoint: {exc}") from None

    @functools.cached_property
    def choice_encoder(self) -> NumpyChoiceEncoder | None:
        """The choice posterior in numpy (model/inference/numpy_choice.py), None for a model without a choice latent;
        an error names the checkpoint when its weights do not fit its config."""
        if self.config.generator.choice_dim < 1:
            return None
        try:
            return NumpyChoiceEncoder(self.weights, self.config, self.pose_dim)
        except GesturecastError as exc:
            raise InputFileError(self.path, f"inconsistent checkpoint: {exc}") from None

    def add_style_clip(self, name: str, path: Path) -> tuple[np.ndarray, np.ndarray]:
        """Read and encode a BVH exemplar, kept as style `name` (so switching to it later reads no file), with the
        choice prior fitted to its own choices when its motion lies within the training motion's
        (model/inference/numpy_choice.py); a clip whose values or embedding are not sane is an InputFileError
        naming it."""
        if name in self.styles:
            raise InputFileError(path, f"style clip name {name!r} is already one of the model's styles")
        features = self.style_clip_features(path, MAX_CLIP_FRAMES)
        mu, logvar = self.style_encoder.encode(features[:STYLE_CLIP_FRAMES])
        problem = style_vector_problem(mu, logvar)
        if problem is not None:
            raise InputFileError(path, f"style clip encodes to an unusable style: {problem}")
        constant = self.motion_norm.constant()
        if self.choice_encoder is not None and share_outside(features, constant) <= MAX_OUTSIDE:
            posterior = self.choice_encoder.encode(posterior_input(features, constant))
            self.clip_priors[name] = clip_choice_prior(*posterior, self.numpy_model.choice_prior_of(mu))
        self.clips[name] = mu, logvar
        return self.clips[name]

    def choice_prior(
        self, style: str, embedding: np.ndarray, blend: Sequence[tuple[str, float]] = ()
    ) -> tuple[np.ndarray, np.ndarray]:
        """The choice latent's prior (mean (dim,), factor (dim, dim) of its covariance) for a stream styled `style` that
        steps with `embedding` (its mu or a sample of it): a BVH exemplar's own, fitted to its choices, else (a named
        style, a blend of styles, a clip whose motion lies outside the training motion's) the learned prior of the
        embedding, whose factor is diagonal."""
        if not blend:
            self.style_distribution(style)  # a clip not read yet is read and encoded, its prior fitted
            if style in self.clip_priors:
                return self.clip_priors[style]
        mean, scale = self.numpy_model.choice_prior_of(embedding)
        return mean, np.diag(scale)

    def style_clip_features(self, path: Path, max_frames: int = STYLE_CLIP_FRAMES) -> np.ndarray:
        """Normalised pose features (M, D) float32 of a BVH exemplar (at most `max_frames`): a clip with every joint of
        the model's skeleton is read as it is, any other is retargeted onto it by the shipped skeleton maps."""
        motion = resample(read_bvh(path), self.fps)
        if all(name in motion.skeleton.names for name in self.skeleton.names):
            motion = select_joints(motion, list(self.skeleton.names))
        else:
            motion = retarget_clip(motion, self.skeleton, path)
        if motion.num_frames < 2:
            raise InputFileError(path, "style clip is too short (needs at least 2 frames)")
        features, _ = motion_to_features(motion, self.layout.root_joint, self.layout.forward_axis)
        clip = self.motion_norm.apply(_float32(features[:max_frames]))
        if not np.isfinite(clip).all() or float(np.abs(clip).max()) > MAX_STYLE_Z:
            raise InputFileError(
                path,
                f"style clip values are absurd: beyond {MAX_STYLE_Z:g} standard deviations of "
                "the training motion (positions in the wrong units, or corrupt)",
            )
        return clip

    def style_embedding(
        self, style: str, blend: list[tuple[str, float]] = (), seed: int | None = None, temperature: float = 0.0
    ) -> np.ndarray:
        """The 64-d embedding (float32): mu of `style` (or mu + temperature * sigma * eps when > 0, eps ~ N(0, I)
        seeded), linearly blended with other styles given as (style, weight) pairs."""
        if not (math.isfinite(temperature) and 0.0 <= temperature <= MAX_TEMPERATURE):
            raise GesturecastError(f"temperature must be a number from 0 to {MAX_TEMPERATURE:g}, got {temperature}")
        mu, logvar = self.style_distribution(style)
        embedding = mu.copy()
        if temperature > 0:
            embedding = sample_style(mu, logvar, seed, temperature)
        if blend:
            total = sum(w for _, w in blend)
            if not 0.0 <= total <= 1.0:
                raise GesturecastError(f"blend weights must sum to a value in [0, 1], got {total}")
            mixed = (1.0 - total) * embedding + sum(w * self.style_distribution(s)[0] for s, w in blend)
            embedding = mixed.astype(np.float32)
        return embedding

    def initial_pose(self) -> np.ndarray:
        """y_{-1}, where every stream starts: the training data's normalised rest pose (`rest_pose`), a copy."""
        return self.rest_pose.copy()

    def choice_schedule(self, seed: int) -> ChoiceSchedule | None:
        """The seeded choice latent of one stream (model/nets/choice_noise.py), or None when the model has none."""
        g = self.config.generator
        return ChoiceSchedule(g.choice_dim, g.choice_frames, g.choice_blend, seed) if g.choice_dim > 0 else None

    def choice_latents(
        self,
        seed: int,
        frames: int,
        embedding: np.ndarray,
        repeat_every: int | None = None,
        prior: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray | None:
        """The choice latent of each of `frames` frames (frames, choice_dim) that a stream seeded with `seed` steps
        with under the style `embedding` (latent,) and the choice `prior` (mean and scale or factor: `prior_latent`;
        default the embedding's learned prior; `choice_prior` gives a style's), or None when the model has none:
        offline generation equals streaming. With `repeat_every` (a whole number of segments), the draws of its first
        that many frames come round again and again, crossfaded in like any new draw (evaluation's stability run,
        whose audio loops)."""
        schedule = self.choice_schedule(seed)
        if schedule is None or frames < 1:
            return None
        g = self.config.generator
        segments = schedule.segments(frames)
        if repeat_every is not None:
            if repeat_every < 1 or repeat_every % g.choice_frames:
                raise GesturecastError(
                    f"choices can repeat every whole number of {g.choice_frames}-frame segments, not {repeat_every}"
                )
            segments = np.resize(segments[: repeat_every // g.choice_frames], segments.shape)
        noise = choice_path(segments[None], frames, g.choice_frames, g.choice_blend)[0]
        return prior_latent(*(self.numpy_model.choice_prior_of(embedding) if prior is None else prior), noise)

    def audio_features(self, features: np.ndarray) -> np.ndarray:
        """Normalised speech features (T, 81), float32."""
        return self.audio_norm.apply(np.asarray(features, dtype=np.float32))
