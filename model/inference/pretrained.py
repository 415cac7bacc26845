"""A trained model as a checkpoint gives it back: the networks in eval mode plus everything needed to
turn audio into poses on the model's skeleton (normalisers, feature layout, skeletons, named styles)."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path

import numpy as np
import torch

from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.features.motion_features import FeatureLayout, Normalizer, motion_to_features
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.geometry.clip_retarget import retarget_clip
from gesturecast.model.geometry.skeleton import Skeleton, resample, select_joints
from gesturecast.model.inference.numpy_step import NumpyStepModel, pack_model
from gesturecast.model.nets.checkpoint import load_checkpoint
from gesturecast.model.nets.choices import ChoiceSchedule, choice_path
from gesturecast.model.nets.config import ModelConfig
from gesturecast.model.nets.networks import GestureModel

DEFAULT_MODEL = "default"
#: Style temperatures beyond this scale sigma to no use (the WebSocket variation control has the same bound).
MAX_TEMPERATURE = 10.0
#: A style vector's mu beyond this (its prior is N(0, 1)) or a logvar outside this range is not a trained model's.
MAX_STYLE_MU, LOGVAR_RANGE = 100.0, (-40.0, 10.0)
#: A style clip's normalised features beyond this many standard deviations are absurd (positions of 1e300 cm...).
MAX_STYLE_Z = 1e6


def asset_path(name: str) -> Path:
    """A file shipped in the package's assets folder (the default model, the demo speech)."""
    return Path(str(files("gesturecast.model") / "assets" / name))


def default_model_path() -> Path:
    """The checkpoint shipped inside the package (`--model default`)."""
    return asset_path("default.pt")


def weights_mismatch(expected: dict[str, torch.Tensor], weights: object) -> str | None:
    """What keeps `weights` from loading into a model whose state dict is `expected` (None when they fit)."""
    if not isinstance(weights, dict):
        return "the weights are not a mapping of tensors"
    shape = _tensor_shape
    wrong = [key for key in expected if key in weights and shape(weights[key]) != tuple(expected[key].shape)]
    missing = [key for key in expected if key not in weights]
    unexpected = [key for key in weights if key not in expected]
    if wrong:
        key = wrong[0]
        found = list(shape(weights[key])) if shape(weights[key]) is not None else type(weights[key]).__name__
        first = f"{key} is {found} in the file, {list(expected[key].shape)} for the config"
    elif missing:
        first = f"{missing[0]} is missing"
    elif unexpected:
        first = f"{unexpected[0]} is not part of the model"
    else:
        return None
    count = len(wrong) + len(missing) + len(unexpected)
    return f"{count} tensor{'s' if count > 1 else ''} do not fit, e.g. {first}"


def _tensor_shape(value: object) -> tuple[int, ...] | None:
    """The shape of a tensor, None for anything else."""
    return tuple(value.shape) if isinstance(value, torch.Tensor) else None


def style_vector_problem(mu: torch.Tensor, logvar: torch.Tensor) -> str | None:
    """What makes a style's (mu, logvar) unusable (non-finite, or beyond MAX_STYLE_MU / LOGVAR_RANGE), or None."""
    if not (torch.isfinite(mu).all() and torch.isfinite(logvar).all()):
        return "mu or logvar holds NaN or infinite values"
    low, high = LOGVAR_RANGE
    if float(mu.abs().max()) > MAX_STYLE_MU or not low <= float(logvar.min()) <= float(logvar.max()) <= high:
        return f"mu beyond +-{MAX_STYLE_MU:g} or logvar outside {low:g}..{high:g}: not a trained style"
    return None


def build_model(config: ModelConfig, pose_dim: int, weights: object) -> GestureModel:
    """The networks of `config` holding `weights`; the shapes are checked on a storage-less (meta) copy first,
    so another config's weights give a clear error and a crafted config cannot allocate huge tensors."""
    with torch.device("meta"):
        expected = GestureModel(config, pose_dim).state_dict()
    problem = weights_mismatch(expected, weights)
    if problem is not None:
        raise GesturecastError(f"weights do not fit its config '{config.name}' (saved by another config?): {problem}")
    model = GestureModel(config, pose_dim)
    model.load_state_dict(weights)
    return model


@dataclass
class PretrainedModel:
    """Networks and their data conventions, read from one checkpoint."""

    path: Path
    config: ModelConfig
    model: GestureModel
    skeleton: Skeleton
    full_skeleton: Skeleton
    layout: FeatureLayout
    audio_norm: Normalizer
    motion_norm: Normalizer
    styles: dict[str, tuple[torch.Tensor, torch.Tensor]]
    fps: float
    rest_pose: torch.Tensor  # (D,) normalised; zeros (the mean pose) for checkpoints made before it was stored
    clips: dict[str, tuple[torch.Tensor, torch.Tensor]] = field(default_factory=dict)  # encoded style clips, by name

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
            model = build_model(config, int(content["pose_dim"]), content["state_dict"])
            loaded = cls(
                path,
                config,
                model.eval(),
                Skeleton.from_dict(content["skeleton"]),
                Skeleton.from_dict(data["full_skeleton"]),
                layout,
                Normalizer.from_dict(content["normalizers"]["audio"]),
                Normalizer.from_dict(content["normalizers"]["motion"]),
                {
                    name: (torch.tensor(v["mu"], dtype=torch.float32), torch.tensor(v["logvar"], dtype=torch.float32))
                    for name, v in content["styles"].items()
                },
                float(data["fps"]),
                torch.tensor(data.get("rest_pose", [0.0] * layout.dim), dtype=torch.float32),
            )
        except (GesturecastError, RuntimeError, KeyError, TypeError, ValueError) as exc:
            raise InputFileError(path, f"inconsistent checkpoint: {str(exc).splitlines()[0]}") from None
        if (
            layout.dim != loaded.model.pose_dim
            or loaded.skeleton.num_joints != layout.num_joints
            or loaded.rest_pose.shape != (layout.dim,)
        ):
            raise InputFileError(path, "inconsistent checkpoint: feature layout does not match the networks")
        for name, (mu, logvar) in loaded.styles.items():
            problem = style_vector_problem(mu, logvar)
            if problem is not None:
                raise InputFileError(path, f"checkpoint style {name!r}: {problem}")
        return loaded

    @functools.cached_property
    def inference_model(self) -> GestureModel:
        """The networks as fp32 inference runs them (generator weights pre-transposed: model/inference/numpy_step.py),
        built on first use; streaming, offline generation and evaluation all step this one."""
        return pack_model(self.model)

    @functools.cached_property
    def numpy_model(self) -> NumpyStepModel:
        """The frame step in numpy on the inference model's weights (model/inference/numpy_step.py): what streams
        step by default."""
        return NumpyStepModel(self.inference_model)

    def style_distribution(self, style: str) -> tuple[torch.Tensor, torch.Tensor]:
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

    def add_style_clip(self, name: str, path: Path) -> tuple[torch.Tensor, torch.Tensor]:
        """Read and encode a BVH exemplar, kept as style `name` (so switching to it later reads no file); a clip
        whose values or embedding are not sane is an InputFileError naming it."""
        if name in self.styles:
            raise InputFileError(path, f"style clip name {name!r} is already one of the model's styles")
        clip = self.style_clip_features(path)
        with torch.no_grad():
            mu, logvar = self.model.encode_style(clip[None])
        problem = style_vector_problem(mu[0], logvar[0])
        if problem is not None:
            raise InputFileError(path, f"style clip encodes to an unusable style: {problem}")
        self.clips[name] = mu[0], logvar[0]
        return self.clips[name]

    def style_clip_features(self, path: Path, max_frames: int = 512) -> torch.Tensor:
        """Normalised pose features (M, D) of a BVH exemplar (at most `max_frames`): a clip with every joint of the
        model's skeleton is read as it is, any other is retargeted onto it by the shipped skeleton maps."""
        motion = resample(read_bvh(path), self.fps)
        if all(name in motion.skeleton.names for name in self.skeleton.names):
            motion = select_joints(motion, list(self.skeleton.names))
        else:
            motion = retarget_clip(motion, self.skeleton, path)
        if motion.num_frames < 2:
            raise InputFileError(path, "style clip is too short (needs at least 2 frames)")
        features, _ = motion_to_features(motion, self.layout.root_joint, self.layout.forward_axis)
        clip = self.motion_norm.apply(torch.from_numpy(features[:max_frames]).float())
        if not torch.isfinite(clip).all() or float(clip.abs().max()) > MAX_STYLE_Z:
            raise InputFileError(
                path,
                f"style clip values are absurd: beyond {MAX_STYLE_Z:g} standard deviations of "
                "the training motion (positions in the wrong units, or corrupt)",
            )
        return clip

    def style_embedding(
        self, style: str, blend: list[tuple[str, float]] = (), seed: int | None = None, temperature: float = 0.0
    ) -> torch.Tensor:
        """The 64-d embedding: mu of `style` (or a sample scaled by `temperature` when > 0, seeded),
        linearly blended with other styles given as (style, weight) pairs."""
        if not (math.isfinite(temperature) and 0.0 <= temperature <= MAX_TEMPERATURE):
            raise GesturecastError(f"temperature must be a number from 0 to {MAX_TEMPERATURE:g}, got {temperature}")
        mu, logvar = self.style_distribution(style)
        embedding = mu
        if temperature > 0:
            embedding = self.model.style_encoder.sample(mu, logvar, seed, temperature)
        if blend:
            total = sum(w for _, w in blend)
            if not 0.0 <= total <= 1.0:
                raise GesturecastError(f"blend weights must sum to a value in [0, 1], got {total}")
            embedding = (1.0 - total) * embedding + sum(w * self.style_distribution(s)[0] for s, w in blend)
        return embedding

    def initial_pose(self) -> torch.Tensor:
        """y_{-1}, where every stream starts: the training data's normalised rest pose (`rest_pose`)."""
        return self.rest_pose.clone()

    def choice_schedule(self, seed: int) -> ChoiceSchedule | None:
        """The seeded choice latent of one stream (model/nets/choices.py), or None when the model has none."""
        g = self.config.generator
        return ChoiceSchedule(g.choice_dim, g.choice_frames, g.choice_blend, seed) if g.choice_dim > 0 else None

    def choice_latents(self, seed: int, frames: int, embedding: torch.Tensor) -> torch.Tensor | None:
        """The choice latent of each of `frames` frames (frames, choice_dim) that a stream seeded with `seed` steps
        with under the style `embedding` (latent,), or None when the model has none: offline generation equals
        streaming."""
        schedule = self.choice_schedule(seed)
        if schedule is None or frames < 1:
            return None
        g = self.config.generator
        noise = choice_path(torch.from_numpy(schedule.segments(frames))[None], frames, g.choice_frames, g.choice_blend)
        with torch.no_grad():
            return self.inference_model.choice_latent(embedding.to(noise.dtype), noise[0])

    def audio_features(self, features: np.ndarray) -> torch.Tensor:
        """Normalised speech features (T, 81) as a float tensor (normalised in numpy: cheaper per frame, same
        float32 arithmetic)."""
        return torch.from_numpy(self.audio_norm.apply(np.asarray(features, dtype=np.float32)))
