"""Offline generation (`gesturecast generate`): a WAV file and a style in, a 30 fps BVH on the model's
full skeleton out (dropped joints restored at rest), optionally several style variations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from gesturecast.model.core.atomic import check_writable
from gesturecast.model.features.arm_drift import ArmDrift
from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.features.motion_decoding import features_to_motion
from gesturecast.model.features.pause_hold import PauseHold
from gesturecast.model.features.silence import frame_levels
from gesturecast.model.features.speech_features import SpeechFeatureConfig, speech_features
from gesturecast.model.features.wrist_lag import WristLag
from gesturecast.model.geometry.bvh import write_bvh
from gesturecast.model.geometry.skeleton import Motion, restore_joints
from gesturecast.model.inference.pretrained import PretrainedModel


def generate_features(
    model: PretrainedModel,
    audio: np.ndarray,
    embedding: np.ndarray,
    seed: int = 0,
    prior: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Raw pose features (T, D) for 16 kHz mono audio, a style embedding and its choice prior (`PretrainedModel.
    choice_prior`; default the embedding's learned one), the choices and the arms' drift drawn with `seed`, the hold
    in pauses and the hands' follow-through applied (the same math as a stream with that seed)."""
    cfg = SpeechFeatureConfig(fps=int(model.fps))
    feats = model.audio_features(speech_features(audio, cfg))
    choices = model.choice_latents(seed, feats.shape[0], embedding, prior=prior)
    return features_with_choices(model, feats, embedding, choices, frame_levels(audio, feats.shape[0], cfg), seed)


def features_with_choices(
    model: PretrainedModel,
    feats: np.ndarray,
    embedding: np.ndarray,
    choices: np.ndarray | None,
    levels: np.ndarray,
    seed: int,
) -> np.ndarray:
    """Raw pose features (T, D) for normalised audio features (T, 81), a style embedding, the choice latent of every
    frame (T, choice_dim; None for a model without one) and each frame's audio level (T,, dBFS: model/features/
    silence.py), with the hold in pauses, the arms' drift (drawn with `seed`) and the hands' follow-through applied
    (torch's sequence forward)."""
    tensor = torch.from_numpy
    with torch.no_grad():
        pred = model.inference_model.generate(
            tensor(feats)[None],
            tensor(embedding),
            tensor(model.initial_pose()),
            None if choices is None else tensor(choices)[None],
        )[0]
    features = model.motion_norm.invert(pred.double().numpy())
    hold = PauseHold(model.layout, model.skeleton, model.fps)
    drift = ArmDrift(model.layout, model.skeleton, model.fps, seed)
    wrists = WristLag(model.layout, model.skeleton, model.fps)
    for row, level in zip(features, levels):  # frame by frame, as a stream applies them
        hold.apply(row, float(level))
        drift.apply(row, float(level))
        wrists.apply(row)
    return features


def features_to_full_motion(model: PretrainedModel, features: np.ndarray) -> Motion:
    """Pose features -> Motion on the model's full skeleton (dropped joints at rest)."""
    motion = features_to_motion(features, model.layout, model.skeleton, model.fps)
    return restore_joints(motion, model.full_skeleton)


def variation_paths(out: Path, count: int) -> list[Path]:
    """`out` itself for one output, else out_01.bvh, out_02.bvh, ..."""
    if count == 1:
        return [out]
    return [out.with_name(f"{out.stem}_{i + 1:02d}{out.suffix}") for i in range(count)]


def generate_files(
    model: PretrainedModel,
    wav: str | Path,
    style: str,
    out: str | Path,
    seed: int = 0,
    variations: int = 1,
    temperature: float = 1.0,
    blend: list[tuple[str, float]] = (),
) -> list[Path]:
    """Write one BVH per variation; a single output uses the style's mean (mu) and the choices of `seed`, variation i
    samples the style and draws the choices with seed + i."""
    paths = variation_paths(Path(out), variations)
    for path in paths:
        check_writable(path, inputs=[wav, style if style.endswith(".bvh") else None])
    audio = load_audio(wav)
    embeddings = (
        [model.style_embedding(style, blend)]
        if variations == 1
        else [model.style_embedding(style, blend, seed=seed + i, temperature=temperature) for i in range(variations)]
    )
    motions = [
        features_to_full_motion(
            model, generate_features(model, audio, e, seed + i, model.choice_prior(style, e, blend))
        )
        for i, e in enumerate(embeddings)
    ]
    for path, motion in zip(paths, motions):
        write_bvh(path, motion)
    return paths
