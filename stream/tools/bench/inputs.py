"""What the bench measures on: speech-like test audio cut into one chunk per pose frame, and a checkpoint (the
one given, the shipped model, or random weights of a model config on the humanoid skeleton)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from gesturecast.model.features.motion_features import Normalizer, motion_to_features
from gesturecast.model.features.speech_features import SpeechFeatureConfig, samples_needed
from gesturecast.model.geometry.humanoid import humanoid_skeleton
from gesturecast.model.geometry.skeleton import Motion, Skeleton, drop_joints_matching
from gesturecast.model.inference.pretrained import DEFAULT_MODEL, default_model_path
from gesturecast.model.nets.checkpoint import save_checkpoint
from gesturecast.model.nets.config import load_config

RANDOM_STYLE = "random"


def synthetic_speech(seconds: float, sr: int = 16000, seed: int = 0) -> np.ndarray:
    """Speech-like test audio: a 110-140 Hz harmonic voice plus noise, syllables at ≈4 Hz, short pauses."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * sr)) / sr
    pitch = 125.0 + 15.0 * np.sin(2 * np.pi * 0.3 * t)
    phase = 2 * np.pi * np.cumsum(pitch) / sr
    voice = sum(np.sin(k * phase) / k for k in range(1, 8))
    envelope = np.clip(np.sin(2 * np.pi * 4.0 * t), 0.0, None) * (np.sin(2 * np.pi * 0.25 * t) > -0.7)
    return (0.1 * envelope * (voice + 0.3 * rng.standard_normal(t.shape))).astype(np.float64)


def frame_chunks(audio: np.ndarray, frames: int, cfg: SpeechFeatureConfig) -> list[np.ndarray]:
    """Audio cut so that chunk k completes exactly pose frame k (as a live source delivers it)."""
    ends = samples_needed(np.arange(frames), cfg)
    starts = np.concatenate([[0], ends[:-1]])
    return [audio[a:b] for a, b in zip(starts, ends)]


def random_checkpoint_content(config: str, seed: int = 0, full_skeleton: Skeleton | None = None) -> dict[str, Any]:
    """A loadable checkpoint of `config` (small, paper or a TOML) with random weights on `full_skeleton` (default
    the humanoid) less the config's dropped joints; motion statistics centred on its rest pose, so decoded poses
    stay plausible."""
    import torch

    from gesturecast.model.nets.networks import GestureModel

    cfg = load_config(config)
    full = humanoid_skeleton() if full_skeleton is None else full_skeleton
    rest = drop_joints_matching(
        Motion(
            full,
            np.tile([1.0, 0.0, 0.0, 0.0], (2, full.num_joints, 1)),
            np.broadcast_to(full.offsets, (2, full.num_joints, 3)).copy(),
            float(cfg.data.fps),
        ),
        cfg.data.drop,
    )
    skeleton = rest.skeleton
    features, layout = motion_to_features(rest, None)
    torch.manual_seed(seed)
    model = GestureModel(cfg, layout.dim)
    latent = cfg.style_encoder.latent_dim
    return {
        "config": cfg.to_dict(),
        "pose_dim": layout.dim,
        "state_dict": model.state_dict(),
        "normalizers": {
            "audio": Normalizer(np.full(81, -6.0), np.full(81, 2.0)).to_dict(),
            "motion": Normalizer(features[0], np.full(layout.dim, 0.1)).to_dict(),
        },
        "skeleton": skeleton.to_dict(),
        "data": {"full_skeleton": full.to_dict(), "layout": layout.to_dict(), "fps": float(cfg.data.fps)},
        "styles": {RANDOM_STYLE: {"mu": [0.0] * latent, "logvar": [0.0] * latent}},
    }


def is_checkpoint(spec: str) -> bool:
    """Whether `--config` names a checkpoint file rather than a model config."""
    return spec.endswith(".pt") or (Path(spec).is_file() and not spec.endswith(".toml"))


def checkpoint_for(spec: str, workdir: Path) -> tuple[Path, bool]:
    """(checkpoint path, random weights?) for a checkpoint, "default" (the shipped model when this build
    has it), or a config name/TOML (random weights, written into workdir)."""
    if spec == DEFAULT_MODEL and default_model_path().is_file():
        return default_model_path(), False
    if is_checkpoint(spec):
        return Path(spec), False
    path = workdir / "random.pt"
    save_checkpoint(path, random_checkpoint_content(spec))
    return path, True
