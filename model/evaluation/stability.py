"""Closed-loop stability: the generator stepped on its own output for a long run on looped test speech, checked
for NaN and for drift of the hand-speed profile between minutes that hear the same audio and draw the same
choices."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from gesturecast.model.core.progress import Progress
from gesturecast.model.evaluation.decoding import Priors, batch_choices, generate_batch, hand_indices, root_positions
from gesturecast.model.evaluation.metrics import SPEED_EDGES, hellinger, joint_speed, speed_histogram
from gesturecast.model.evaluation.split import EvalTake
from gesturecast.model.evaluation.targets import TARGET_STABILITY
from gesturecast.model.inference.pretrained import PretrainedModel


def stability_takes(takes: Sequence[EvalTake], streams: int) -> list[int]:
    """The takes whose exemplars the stability run streams: the first take of each label, then further takes, up to
    `streams`."""
    order = list(
        dict.fromkeys(
            [
                next(i for i, t in enumerate(takes) if t.label == label)
                for label in dict.fromkeys(t.label for t in takes)
            ]
            + list(range(len(takes)))
        )
    )
    return order[:streams]


def loop_periods(audio: Sequence[np.ndarray], frames: int, period: int) -> int:
    """Whole periods of speech the stability run loops (0: under one period of it): all of it, but at most half
    the run, so that the first period's audio is heard again before the run ends."""
    return min(sum(a.shape[0] for a in audio) // period, max(1, frames // period // 2))


def looped_features(audio: Sequence[np.ndarray], frames: int, period: int) -> np.ndarray:
    """The speech features of the takes one after the other, cut to `loop_periods` whole periods when longer
    than one, repeated until `frames` frames."""
    joined = np.concatenate(list(audio))
    loop = loop_periods(audio, frames, period)
    if loop:
        joined = joined[: loop * period]
    return np.resize(joined, (frames, joined.shape[1]))


def matching_minute(whole: int, loop: int) -> int | None:
    """The last of `whole` complete minutes that hears minute 0's audio again, when the audio repeats every `loop`
    minutes (None when none does)."""
    return (whole - 1) // loop * loop if loop > 0 and whole > loop else None


def _histograms(model: PretrainedModel, features: Sequence[np.ndarray]) -> list[np.ndarray]:
    """The hand-speed histogram of each stream's raw pose features (T, D)."""
    hands = hand_indices(model)
    return [
        speed_histogram(joint_speed(root_positions(model, f)[:, hands], model.fps).ravel(), SPEED_EDGES)
        for f in features
    ]


def seed_floor(
    model: PretrainedModel, first_minute: np.ndarray, embeddings: np.ndarray, histograms: np.ndarray, priors: Priors
) -> float | None:
    """The largest Hellinger distance between each stream's first-minute hand-speed histogram (`histograms`, seeds
    0 .. B-1) and that of the same minute drawn with other seeds (B .. 2B-1): what two draws of the choices differ
    by on the same audio with no drift at all, the floor of the drift figure for a model with a choice latent
    (None without one)."""
    streams = embeddings.shape[0]
    if model.choice_schedule(0) is None:
        return None
    other = generate_batch(model, [first_minute] * streams, embeddings, range(streams, 2 * streams), priors)
    raw = [np.nan_to_num(f, nan=0.0, posinf=0.0, neginf=0.0) for f in other]
    return max(hellinger(a, b) for a, b in zip(histograms, _histograms(model, raw)))


def stability(
    model: PretrainedModel,
    audio: Sequence[np.ndarray],
    embeddings: np.ndarray,
    minutes: float,
    progress: Progress | None = None,
    priors: Priors = None,
) -> dict[str, Any]:
    """Closed-loop stepping of the generator for `minutes` on the test speech, looped after a whole number of minutes
    (at most half the run) with the choice latent's draws looping with it, for each style (one stream per embedding
    and choice prior, batched): no NaN, per-minute mean hand speed, and the Hellinger distance between the first
    minute's hand-speed histogram and that of the last minute which hears the same audio and draws the same choices
    (drift, not the difference between two stretches of speech or two draws), and the last minute's. `progress`
    advances once per minute stepped."""
    fps, hands = model.fps, hand_indices(model)
    minute = int(round(60 * fps))
    frames = max(minute, int(round(minutes * minute)))
    streams = embeddings.shape[0]
    loop = loop_periods(audio, frames, minute)  # minutes before the audio repeats (0: under a minute of it)
    looped = looped_features(audio, frames, minute)
    feats = torch.from_numpy(model.audio_features(looped))
    speeds: list[np.ndarray] = []
    histograms: list[np.ndarray] = []
    peak = torch.zeros(())
    with torch.no_grad():
        speech = model.inference_model.speech_encoder(feats[None]).expand(streams, -1, -1)
        generator = model.inference_model.generator
        # the choices loop with the audio: a minute that hears the first minute's audio again also draws its
        # choices, so what differs between the two is drift alone, not two draws of a stochastic model
        repeat = loop * minute if loop and (loop * minute) % model.config.generator.choice_frames == 0 else None
        choices = batch_choices(model, range(streams), frames, embeddings, repeat, priors)
        choices = None if choices is None else torch.from_numpy(choices)
        styles = torch.from_numpy(embeddings)
        state = generator.init_state(streams, styles, torch.from_numpy(model.initial_pose()))
        chunk = torch.empty(streams, minute, model.layout.dim)
        for t in range(frames):
            if choices is not None:
                generator.restyle(state, generator.condition(styles, choices[:, t]))
            y, state = generator.step(speech[:, t], state)
            peak = torch.maximum(peak, y.abs().amax())
            chunk[:, t % minute] = y
            if t % minute == minute - 1 or t == frames - 1:
                used = t % minute + 1
                raw = model.motion_norm.invert(chunk[:, :used].double().numpy())
                raw = np.nan_to_num(raw, nan=0.0, posinf=0.0, neginf=0.0)
                speed = np.stack([joint_speed(root_positions(model, r)[:, hands], fps) for r in raw])
                speeds.append(speed.mean(axis=(1, 2)))
                histograms.append(np.stack([speed_histogram(s.ravel(), SPEED_EDGES) for s in speed]))
                if progress:
                    progress.update()
    if progress:
        progress.close()
    floor = seed_floor(model, looped[:minute], embeddings, histograms[0], priors)
    matching = matching_minute(frames // minute, loop)
    same = len(histograms) - 1 if matching is None else matching
    distances = [hellinger(a, b) for a, b in zip(histograms[0], histograms[same])]
    literal = [hellinger(a, b) for a, b in zip(histograms[0], histograms[-1])]
    finite = bool(torch.isfinite(peak))
    return {
        "minutes": frames / minute,
        "streams": streams,
        "finite": finite,
        "max_abs_normalised_feature": float(peak),
        "loop_minutes": loop,
        "compared_minute": same,
        "same_audio": matching is not None,
        "hellinger_first_same_audio": max(distances),
        "hellinger_first_last": max(literal),
        "hellinger_between_seeds": floor,
        "hellinger_per_stream": distances,
        "hand_speed_per_minute": np.stack(speeds).T.tolist(),
        "first_minute_histogram": histograms[0].tolist(),
        "compared_minute_histogram": histograms[same].tolist(),
        "passed": finite and max(distances) <= TARGET_STABILITY,
    }
