"""Evaluation of a model on a prepared procedural test split (`gesturecast evaluate`), against the known
ground truth of `gesturecast synth`: style fidelity from exemplars of other takes, timing (beat
consistency, speed profile, acceleration and jerk), diversity of style samples, closed-loop stability,
a 2-D projection of the style embeddings, and a real-speech check. See docs/evaluation.md."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import librosa
import numpy as np
import torch
from scipy.signal import find_peaks

from gesturecast.model.features.audio_io import MODEL_SR, load_audio
from gesturecast.model.training.dataset import PreparedData
from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.core.json_file import read_json
from gesturecast.model.training.generate import generate_features
from gesturecast.model.evaluation.metrics import hellinger, joint_speed, position_error, root_space_positions, speed_histogram
from gesturecast.model.features.motion_features import features_to_motion
from gesturecast.model.core.png import BLACK, GREY, PALETTE, Canvas, Colour, legend, nice_limits, panel_grid
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.core.progress import Progress
from gesturecast.model.synth.corpus import MANIFEST as SYNTH_MANIFEST
from gesturecast.model.synth.style import AXES, PRESETS, STATISTICS, Style, measure_style

DEFAULT_REGION = "height>0.7,extent<0.4"
HANDS = ("LeftHand", "RightHand")
#: Hand-speed histogram bins (cm/s): 5 cm/s wide from 0 to 150, the last bin takes everything above.
SPEED_EDGES = np.linspace(0.0, 150.0, 31)
BC_SIGMA = 0.3
#: A hand-speed local minimum counts as a motion beat when the speed rises by this much (cm/s) on both sides.
BEAT_PROMINENCE = 5.0
TARGET_R = 0.9
TARGET_BC_RATIO = 0.9
TARGET_HELLINGER = 0.15
TARGET_STABILITY = 0.05
TARGET_REAL_SPEECH = 1.5
REAL_SPEECH_GAP_S = 2.0


# --- metrics on plain arrays ----------------------------------------------------------------------------------

def pearson_r(a: Sequence[float], b: Sequence[float]) -> float:
    """Pearson correlation of two equally long series; NaN with fewer than 3 values or a constant series."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.size < 3 or a.std() < 1e-12 or b.std() < 1e-12:
        return math.nan
    return float(np.corrcoef(a, b)[0, 1])


def nan_mean(values: Sequence[float]) -> float:
    """Mean of the finite values; NaN when there are none."""
    finite = [v for v in values if math.isfinite(v)]
    return float(np.mean(finite)) if finite else math.nan


def speed_minima(speed: np.ndarray, fps: float, prominence: float = BEAT_PROMINENCE) -> np.ndarray:
    """Times (s) of the local minima of a speed series (T-1,) (the speed between frames k and k+1 is at (k+0.5)/fps)."""
    minima, _ = find_peaks(-np.asarray(speed, dtype=np.float64), prominence=prominence)
    return (minima + 0.5) / fps


def beat_consistency(onsets: np.ndarray, beats: np.ndarray, sigma: float = BC_SIGMA) -> float:
    """EMAGE's BC: the mean over audio onsets of exp(-d²/2σ²), d = distance to the nearest motion beat (s)."""
    onsets, beats = np.asarray(onsets, dtype=np.float64), np.asarray(beats, dtype=np.float64)
    if onsets.size == 0:
        return math.nan
    if beats.size == 0:
        return 0.0
    distance = np.abs(onsets[:, None] - beats[None, :]).min(axis=1)
    return float(np.mean(np.exp(-distance**2 / (2.0 * sigma**2))))


def hand_beat_consistency(hands: np.ndarray, onsets: np.ndarray, fps: float, sigma: float = BC_SIGMA,
                          prominence: float = BEAT_PROMINENCE) -> float:
    """BC of hand positions (T, H, 3) in cm: motion beats are each hand's speed minima, BC averaged over hands."""
    speed = joint_speed(hands, fps)
    return float(np.mean([beat_consistency(onsets, speed_minima(speed[:, h], fps, prominence), sigma)
                          for h in range(speed.shape[1])]))


def derivative_magnitude(positions: np.ndarray, fps: float, order: int) -> float:
    """Mean magnitude of the order-th time derivative (finite differences) of positions (T, J, 3):
    2 = acceleration, 3 = jerk (units/s², units/s³)."""
    return float(np.linalg.norm(np.diff(positions, n=order, axis=0) * fps**order, axis=-1).mean())


def pairwise_spread(positions: np.ndarray) -> float:
    """Mean joint distance between every pair of variations (V, T, J, 3) of the same speech."""
    count = positions.shape[0]
    if count < 2:
        return math.nan
    distance = np.linalg.norm(positions[:, None] - positions[None, :], axis=-1).mean(axis=(2, 3))
    return float(distance[np.triu_indices(count, 1)].mean())


def pca_2d(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Projection (N, 2) of rows on their first two principal components, and those components' variance shares."""
    centred = np.asarray(x, dtype=np.float64) - np.mean(x, axis=0)
    _, singular, vt = np.linalg.svd(centred, full_matrices=False)
    variance = singular**2
    share = variance[:2] / max(variance.sum(), 1e-12)
    projection = centred @ vt[:2].T
    if projection.shape[1] < 2:
        projection = np.pad(projection, ((0, 0), (0, 2 - projection.shape[1])))
        share = np.pad(share, (0, 2 - share.size))
    return projection, share


def audio_onsets(audio: np.ndarray, sr: int = MODEL_SR) -> np.ndarray:
    """Onset times (s) of speech audio (librosa's spectral-flux onset detector, 10 ms hop)."""
    return librosa.onset.onset_detect(y=np.asarray(audio, dtype=np.float32), sr=sr, hop_length=sr // 100,
                                      units="time")


# --- the held-out style region ----------------------------------------------------------------------------------

def parse_region(text: str) -> list[tuple[str, str, float]]:
    """'height>0.7,extent<0.4' -> [('height', '>', 0.7), ('extent', '<', 0.4)]; every term must hold."""
    terms = []
    for part in text.split(","):
        op = ">" if ">" in part else "<"
        axis, _, value = part.partition(op)
        try:
            bound = float(value)
        except ValueError:
            bound = math.nan
        if axis.strip() not in AXES or not 0.0 <= bound <= 1.0:
            raise GesturecastError(f"--region {text!r}: expected terms like height>0.7,extent<0.4 "
                                   f"(axes: {', '.join(AXES)}; bounds in [0, 1])")
        terms.append((axis.strip(), op, bound))
    return terms


def in_region(style: dict[str, float], region: list[tuple[str, str, float]]) -> bool:
    """Whether a style {axis: value} satisfies every term of a parsed region."""
    return all(style[a] > v if op == ">" else style[a] < v for a, op, v in region)


def held_out_styles(region: str, count: int, seed: int = 0) -> list[Style]:
    """`count` styles drawn uniformly inside a region (the constrained axes within their bounds, the others in [0, 1])."""
    rng = np.random.default_rng(seed)
    low, high = np.zeros(len(AXES)), np.ones(len(AXES))
    for axis, op, value in parse_region(region):
        i = AXES.index(axis)
        if op == ">":
            low[i] = max(low[i], value)
        else:
            high[i] = min(high[i], value)
    if (low >= high).any():
        raise GesturecastError(f"--region {region!r} is empty")
    return [Style.from_vector(rng.uniform(low, high)) for _ in range(count)]


# --- the test split -----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class EvalTake:
    """One test take: prepared features (raw, unnormalised), its ground-truth style and source files."""

    name: str
    label: str
    style: np.ndarray
    in_region: bool
    audio: np.ndarray
    truth: np.ndarray
    wav: Path
    bvh: Path
    group: int


def _synth_manifest(corpus: Path) -> dict[str, Any]:
    """The takes of a synth corpus's manifest, with a clear error for a folder that is not one."""
    path = corpus / SYNTH_MANIFEST
    if not path.is_file():
        raise InputFileError(corpus, f"not a `gesturecast synth` corpus (no {SYNTH_MANIFEST})")
    manifest = read_json(path)
    if not isinstance(manifest, dict) or not isinstance(manifest.get("takes"), dict):
        raise InputFileError(path, "no 'takes' object")
    return manifest["takes"]


def load_split(data_dir: str | Path, corpus_dir: str | Path, region: list[tuple[str, str, float]],
               group: int = 0, prefix: str = "") -> list[EvalTake]:
    """The takes of a prepared split that its source synth corpus describes (mirrored copies are skipped)."""
    data, corpus = PreparedData.load(data_dir), Path(corpus_dir)
    takes = _synth_manifest(corpus)
    out = []
    for take in data.takes:
        entry = takes.get(take.name)
        if entry is None:
            continue
        style = {a: float(entry["style"][a]) for a in AXES}
        out.append(EvalTake(prefix + take.name, str(entry["style_label"]), np.array([style[a] for a in AXES]),
                            in_region(style, region), take.audio, take.motion, corpus / f"{take.name}.wav",
                            corpus / f"{take.name}.bvh", group))
    if not out:
        raise InputFileError(data.root, f"none of its takes is in {corpus / SYNTH_MANIFEST} (was it prepared from it?)")
    return out


def check_compatible(model: PretrainedModel, data_dir: str | Path) -> None:
    """Refuse a split prepared with another skeleton or feature layout than the model's."""
    manifest = PreparedData.load(data_dir).manifest
    if manifest["layout"] != model.layout.to_dict() or manifest["skeleton"]["names"] != list(model.skeleton.names):
        raise InputFileError(Path(data_dir), "prepared with another skeleton or feature layout than the model "
                                             "(prepare it with the model's config)")


def choose_exemplars(takes: Sequence[EvalTake]) -> list[int]:
    """For each take, the nearest other take in style space of the same corpus: among those with the same preset
    label when there are any, else among all (for 'random' and 'custom' styles)."""
    chosen = []
    for i, take in enumerate(takes):
        others = [j for j, t in enumerate(takes) if j != i and t.group == take.group] or \
                 [j for j in range(len(takes)) if j != i]
        if not others:
            raise GesturecastError("evaluation needs at least two test takes (an exemplar must come from another take)")
        same = [j for j in others if take.label in PRESETS and takes[j].label == take.label]
        pool = same or others
        chosen.append(min(pool, key=lambda j: (float(np.linalg.norm(takes[j].style - take.style)), j)))
    return chosen


# --- generation and decoding ----------------------------------------------------------------------------------------

def generate_batch(model: PretrainedModel, audio: Sequence[np.ndarray], embeddings: torch.Tensor) -> list[np.ndarray]:
    """Raw pose features for each (speech features (T_i, 81), embedding) pair, batched (zero-padded at the end,
    which a causal model never sees)."""
    lengths = [len(a) for a in audio]
    feats = torch.zeros(len(audio), max(lengths), model.audio_norm.mean.shape[0])
    for i, a in enumerate(audio):
        feats[i, :len(a)] = model.audio_features(a)
    with torch.no_grad():
        pred = model.inference_model.generate(feats, embeddings, model.initial_pose())
    return [model.motion_norm.invert(pred[i, :n].double().numpy()) for i, n in enumerate(lengths)]


def unit_scale(model: PretrainedModel) -> float:
    """Factor from skeleton units to centimetres."""
    return 100.0 if model.skeleton.units == "m" else 1.0


def root_positions(model: PretrainedModel, features: np.ndarray) -> np.ndarray:
    """Joint positions (T, J, 3) in cm in each frame's root frame."""
    return root_space_positions(features, model.layout, model.skeleton, model.fps) * unit_scale(model)


def style_statistics(model: PretrainedModel, features: np.ndarray) -> dict[str, float]:
    """measure_style of decoded pose features (the same function for ground truth and generated motion)."""
    return measure_style(features_to_motion(features, model.layout, model.skeleton, model.fps))


def hand_indices(model: PretrainedModel) -> list[int]:
    """Joint indices of the two hands in the model's skeleton."""
    missing = [h for h in HANDS if h not in model.skeleton.names]
    if missing:
        raise GesturecastError(f"the model's skeleton lacks {', '.join(missing)} (evaluation measures the hands)")
    return [model.skeleton.index(h) for h in HANDS]


# --- the sections of the report ----------------------------------------------------------------------------------

def style_fidelity(takes: Sequence[EvalTake], exemplars: Sequence[int], truth: Sequence[dict[str, float]],
                   generated: Sequence[dict[str, float]]) -> dict[str, Any]:
    """Pearson r across takes, per statistic, of generated vs ground truth (all, held-out region, outside), of
    generated vs the exemplar's ground truth, and of the ground truth vs the exemplar's ground truth (what a model
    that reproduced its exemplar's style exactly would score: the ceiling the exemplars allow); with the per-take
    numbers."""
    inside = np.array([t.in_region for t in takes])
    statistics = {}
    for axis in AXES:
        gen = np.array([g[axis] for g in generated])
        true = np.array([t[axis] for t in truth])
        statistics[axis] = {
            "statistic": STATISTICS[axis],
            "r_all": pearson_r(gen, true), "r_held_out": pearson_r(gen[inside], true[inside]),
            "r_outside": pearson_r(gen[~inside], true[~inside]),
            "r_vs_exemplar": pearson_r(gen, true[list(exemplars)]),
            "r_exemplar_truth": pearson_r(true, true[list(exemplars)]),
            "mean_truth": float(true.mean()), "mean_generated": float(gen.mean()),
        }
    distance = [float(np.linalg.norm(takes[e].style - t.style)) for t, e in zip(takes, exemplars)]
    per_take = [{"name": t.name, "label": t.label, "in_region": t.in_region, "exemplar": takes[e].name,
                 "exemplar_style_distance": d, "truth": tr, "generated": g}
                for t, e, d, tr, g in zip(takes, exemplars, distance, truth, generated)]
    return {"takes": len(takes), "held_out_takes": int(inside.sum()), "statistics": statistics,
            "exemplar_style_distance_mean": float(np.mean(distance)), "per_take": per_take}


@dataclass
class TakeMotion:
    """Decoded motion of one take used by the timing metrics: root-space positions (cm) and audio onsets."""

    truth: np.ndarray
    generated: np.ndarray
    onsets: np.ndarray


def timing_metrics(motions: Sequence[TakeMotion], hands: list[int], fps: float) -> dict[str, Any]:
    """BC (generated, ground truth, ground truth against another take's onsets, and both counting every speed
    minimum as a beat), the hand-speed profile Hellinger distance, and mean acceleration and jerk, over a set of takes."""
    if not motions:
        return {"takes": 0}
    bc_gen = [hand_beat_consistency(m.generated[:, hands], m.onsets, fps) for m in motions]
    bc_true = [hand_beat_consistency(m.truth[:, hands], m.onsets, fps) for m in motions]
    shifted = [hand_beat_consistency(m.truth[:, hands], other.onsets[other.onsets < len(m.truth) / fps], fps)
               for m, other in zip(motions, list(motions[1:]) + list(motions[:1]))] if len(motions) > 1 else [math.nan]
    speed = {k: np.concatenate([joint_speed(getattr(m, k)[:, hands], fps).ravel() for m in motions])
             for k in ("truth", "generated")}
    hist = {k: speed_histogram(v, SPEED_EDGES) for k, v in speed.items()}
    bc_g, bc_t = nan_mean(bc_gen), nan_mean(bc_true)
    every_minimum = {k: nan_mean([hand_beat_consistency(getattr(m, key)[:, hands], m.onsets, fps, prominence=0.0)
                                  for m in motions]) for k, key in (("generated", "generated"), ("ground_truth", "truth"))}

    def mean_derivative(key: str, order: int) -> float:
        return float(np.mean([derivative_magnitude(getattr(m, key), fps, order) for m in motions]))

    return {
        "takes": len(motions),
        "bc_generated": bc_g, "bc_ground_truth": bc_t, "bc_ratio": bc_g / bc_t if bc_t > 0 else math.nan,
        "bc_ground_truth_mismatched_audio": nan_mean(shifted),
        "bc_every_minimum": every_minimum,
        "hellinger_hand_speed": hellinger(hist["truth"], hist["generated"]),
        "hand_speed_mean": {"generated": float(speed["generated"].mean()), "ground_truth": float(speed["truth"].mean())},
        "hand_speed_histogram": {"edges": SPEED_EDGES.tolist(), "generated": hist["generated"].tolist(),
                                 "ground_truth": hist["truth"].tolist()},
        "acceleration": {"generated": mean_derivative("generated", 2), "ground_truth": mean_derivative("truth", 2)},
        "jerk": {"generated": mean_derivative("generated", 3), "ground_truth": mean_derivative("truth", 3)},
    }


def diversity(model: PretrainedModel, takes: Sequence[EvalTake], distributions: Sequence[tuple[torch.Tensor, torch.Tensor]],
              variations: int, seed: int = 0) -> dict[str, Any]:
    """Spread between `variations` style samples (temperature 1, seeds seed..seed+V-1) of each take's own exemplar
    on its speech: mean pairwise joint distance (cm) per take, averaged."""
    embeddings = torch.stack([model.model.style_encoder.sample(mu, logvar, seed + v, 1.0)
                              for mu, logvar in distributions for v in range(variations)])
    audio = [t.audio for t in takes for _ in range(variations)]
    features = generate_batch(model, audio, embeddings)
    spreads = [pairwise_spread(np.stack([root_positions(model, f) for f in features[i * variations:(i + 1) * variations]]))
               for i in range(len(takes))]
    sigma = torch.stack([torch.exp(0.5 * lv) for _, lv in distributions]).mean().item()
    mu_spread = torch.stack([mu for mu, _ in distributions]).std(dim=0).mean().item() if len(distributions) > 1 else math.nan
    return {"takes": len(takes), "variations": variations, "pairwise_cm": float(np.mean(spreads)),
            "per_take_cm": [float(s) for s in spreads], "posterior_sigma_mean": sigma,
            "exemplar_mu_spread_mean": mu_spread}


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


def stability(model: PretrainedModel, audio: Sequence[np.ndarray], embeddings: torch.Tensor, minutes: float,
              progress: Progress | None = None) -> dict[str, Any]:
    """Closed-loop stepping of the generator for `minutes` on the test speech, looped after a whole number of minutes
    (at most half the run), for each style (one stream per embedding, batched): no NaN, per-minute mean hand speed,
    and the Hellinger distance between the first minute's hand-speed histogram and that of the last minute which
    hears the same audio (drift, not the difference between two stretches of speech), and the last minute's.
    `progress` advances once per minute stepped."""
    fps, hands = model.fps, hand_indices(model)
    minute = int(round(60 * fps))
    frames = max(minute, int(round(minutes * minute)))
    streams = embeddings.shape[0]
    loop = loop_periods(audio, frames, minute)  # minutes before the audio repeats (0: under a minute of it)
    feats = model.audio_features(looped_features(audio, frames, minute))
    speeds: list[np.ndarray] = []
    histograms: list[np.ndarray] = []
    peak = torch.zeros(())
    with torch.no_grad():
        speech = model.inference_model.speech_encoder(feats[None]).expand(streams, -1, -1)
        state = model.inference_model.generator.init_state(streams, embeddings, model.initial_pose())
        chunk = torch.empty(streams, minute, model.layout.dim)
        for t in range(frames):
            y, state = model.inference_model.generator.step(speech[:, t], state)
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
    matching = matching_minute(frames // minute, loop)
    same = len(histograms) - 1 if matching is None else matching
    distances = [hellinger(a, b) for a, b in zip(histograms[0], histograms[same])]
    literal = [hellinger(a, b) for a, b in zip(histograms[0], histograms[-1])]
    finite = bool(torch.isfinite(peak))
    return {"minutes": frames / minute, "streams": streams, "finite": finite,
            "max_abs_normalised_feature": float(peak), "loop_minutes": loop, "compared_minute": same,
            "same_audio": matching is not None, "hellinger_first_same_audio": max(distances),
            "hellinger_first_last": max(literal), "hellinger_per_stream": distances,
            "hand_speed_per_minute": np.stack(speeds).T.tolist(), "first_minute_histogram": histograms[0].tolist(),
            "compared_minute_histogram": histograms[same].tolist(),
            "passed": finite and max(distances) <= TARGET_STABILITY}


def style_projection(takes: Sequence[EvalTake], distributions: Sequence[tuple[torch.Tensor, torch.Tensor]]) -> dict[str, Any]:
    """PCA of the exemplar embeddings (mu) of all test takes; how strongly each style axis follows PC1 or PC2."""
    mu = torch.stack([m for m, _ in distributions]).numpy()
    projection, share = pca_2d(mu)
    styles = np.stack([t.style for t in takes])
    follow = {}
    for i, axis in enumerate(AXES):
        r = [abs(pearson_r(projection[:, k], styles[:, i])) for k in range(2)]
        follow[axis] = max((v for v in r if not math.isnan(v)), default=math.nan)
    return {"explained_variance": share.tolist(), "axis_abs_r_with_pc": follow,
            "points": [{"name": t.name, "pc": p.tolist(), "style": dict(zip(AXES, t.style.tolist()))}
                       for t, p in zip(takes, projection)]}


def _noise_floor(audio: np.ndarray, sr: int) -> float:
    """RMS of the quietest tenth of a clip's 25 ms frames (its recording's noise floor)."""
    win = int(0.025 * sr)
    frames = np.lib.stride_tricks.sliding_window_view(audio[: len(audio) // win * win], win)[::win]
    rms = np.sqrt(np.mean(frames.astype(np.float64) ** 2, axis=1))
    return float(np.percentile(rms, 10)) if rms.size else 0.0


def real_speech_signal(clips: Sequence[np.ndarray], gap_s: float = REAL_SPEECH_GAP_S, sr: int = MODEL_SR,
                       seed: int = 0) -> tuple[np.ndarray, list[tuple[float, float]]]:
    """The clips joined with `gap_s` pauses before, between and after them, the pauses filled with white noise at
    the quietest clip's noise floor; returns the signal and the (start, end) seconds of each clip."""
    rng = np.random.default_rng(seed)
    level = min(_noise_floor(c, sr) for c in clips)
    gap = int(round(gap_s * sr))
    parts, spans, cursor = [], [], 0
    for clip in clips:
        parts.append(rng.normal(0.0, level, gap))
        cursor += gap
        parts.append(np.asarray(clip, dtype=np.float64))
        spans.append((cursor / sr, (cursor + len(clip)) / sr))
        cursor += len(clip)
    parts.append(rng.normal(0.0, level, gap))
    return np.concatenate(parts).astype(np.float32), spans


def speaking_mask(spans: Sequence[tuple[float, float]], count: int, fps: float) -> np.ndarray:
    """Which of `count` hand-speed samples (the speed between frames k and k+1, at (k+0.5)/fps) fall in speech."""
    times = (np.arange(count) + 0.5) / fps
    return np.any([(times >= a) & (times < b) for a, b in spans], axis=0)


def real_speech_check(model: PretrainedModel, wav_dir: str | Path,
                      embeddings: dict[str, torch.Tensor]) -> dict[str, Any]:
    """Mean hand speed while speaking vs in the pauses, generating from the WAVs of `wav_dir` (real speech) joined
    with pauses (`real_speech_signal`), through the same causal path as streaming, for each style."""
    wav_dir = Path(wav_dir)
    paths = sorted(wav_dir.glob("*.wav"))
    if not paths:
        raise InputFileError(wav_dir, "no .wav files for the real-speech check")
    signal, spans = real_speech_signal([load_audio(p) for p in paths])
    hands = hand_indices(model)
    per_style, speaking, silent = {}, [], []
    for name, embedding in embeddings.items():
        speed = joint_speed(root_positions(model, generate_features(model, signal, embedding))[:, hands], model.fps)
        speed = speed.mean(axis=1)
        mask = speaking_mask(spans, len(speed), model.fps)
        speaking.append(speed[mask])
        silent.append(speed[~mask])
        per_style[name] = float(speed[mask].mean() / max(speed[~mask].mean(), 1e-9))
    ratio = float(np.concatenate(speaking).mean() / max(np.concatenate(silent).mean(), 1e-9))
    return {"files": [p.name for p in paths], "gap_s": REAL_SPEECH_GAP_S,
            "speaking_speed": float(np.concatenate(speaking).mean()), "silence_speed": float(np.concatenate(silent).mean()),
            "ratio": ratio, "per_style_ratio": per_style, "passed": ratio >= TARGET_REAL_SPEECH}


# --- the whole evaluation ------------------------------------------------------------------------------------------

@dataclass
class EvalOptions:
    """What `evaluate` runs beyond the test split itself."""

    region: str = DEFAULT_REGION
    stability_minutes: float = 60.0
    variations: int = 4
    diversity_takes: int | None = None
    stability_streams: int = 6
    real_speech: Path | None = None
    plots: Path | None = None
    seed: int = 0
    show_progress: bool = False


def stability_embeddings(takes: Sequence[EvalTake], distributions: Sequence[tuple[torch.Tensor, torch.Tensor]],
                         streams: int) -> torch.Tensor:
    """One exemplar embedding per label (first take of each), then further takes, up to `streams`."""
    order = list(dict.fromkeys([next(i for i, t in enumerate(takes) if t.label == label)
                                for label in dict.fromkeys(t.label for t in takes)] + list(range(len(takes)))))
    return torch.stack([distributions[i][0] for i in order[:streams]])


def targets(report: dict[str, Any]) -> dict[str, Any]:
    """Which targets the figures meet (docs/evaluation.md lists them)."""
    stats = report["style_fidelity"]["statistics"]
    timing = report["timing"]["all"]
    out = {
        "style_r_all": {a: bool(s["r_all"] >= TARGET_R) for a, s in stats.items()},
        "style_r_held_out": {a: bool(s["r_held_out"] >= TARGET_R) for a, s in stats.items()},
        "bc_ratio": bool(timing["bc_ratio"] >= TARGET_BC_RATIO),
        "hellinger_hand_speed": bool(timing["hellinger_hand_speed"] <= TARGET_HELLINGER),
        "stability": bool(report["stability"]["passed"]),
    }
    if report.get("real_speech"):
        out["real_speech_ratio"] = bool(report["real_speech"]["passed"])
    return out


def evaluate(model: PretrainedModel, data_dirs: Sequence[str | Path], corpus_dirs: Sequence[str | Path],
             options: EvalOptions = EvalOptions()) -> dict[str, Any]:
    """Run every section on the test split(s) (prepared folder + its synth corpus, in pairs); returns the report."""
    if len(data_dirs) != len(corpus_dirs) or not data_dirs:
        raise GesturecastError("give one --corpus (the synth folder a split was prepared from) per --data folder")
    region = parse_region(options.region)
    takes: list[EvalTake] = []
    for group, (data_dir, corpus_dir) in enumerate(zip(data_dirs, corpus_dirs)):
        check_compatible(model, data_dir)
        prefix = f"{Path(corpus_dir).name}/" if len(data_dirs) > 1 else ""
        takes += load_split(data_dir, corpus_dir, region, group, prefix)
    exemplars = choose_exemplars(takes)
    distributions = [model.style_distribution(str(t.bvh)) for t in takes]
    generated = generate_batch(model, [t.audio for t in takes], torch.stack([distributions[e][0] for e in exemplars]))
    truth = [t.truth.astype(np.float64) for t in takes]
    fidelity = style_fidelity(takes, exemplars, [style_statistics(model, f) for f in truth],
                              [style_statistics(model, f) for f in generated])
    hands = hand_indices(model)
    motions = [TakeMotion(root_positions(model, tr), root_positions(model, g), audio_onsets(load_audio(t.wav)))
               for t, tr, g in zip(takes, truth, generated)]
    motions = [TakeMotion(m.truth, m.generated, m.onsets[m.onsets < len(m.truth) / model.fps]) for m in motions]
    inside = [m for m, t in zip(motions, takes) if t.in_region]
    errors = [position_error(m.generated, m.truth) for m in motions]
    chosen = list(range(len(takes)))[: options.diversity_takes or len(takes)]
    report: dict[str, Any] = {
        "model": str(model.path), "data": [str(d) for d in data_dirs], "corpus": [str(c) for c in corpus_dirs],
        "region": options.region,
        "style_fidelity": fidelity,
        "timing": {"all": timing_metrics(motions, hands, model.fps), "held_out": timing_metrics(inside, hands, model.fps)},
        "diversity": {**diversity(model, [takes[i] for i in chosen], [distributions[i] for i in chosen],
                                  options.variations, options.seed),
                      "position_error_vs_truth_cm": float(np.mean(errors))},
        "stability": stability(model, [t.audio for t in takes],
                               stability_embeddings(takes, distributions, options.stability_streams),
                               options.stability_minutes,
                               Progress(math.ceil(options.stability_minutes), "stability (minutes)")
                               if options.show_progress else None),
        "style_projection": style_projection(takes, distributions),
        "real_speech": None,
    }
    if options.real_speech is not None:
        named = {n: model.style_embedding(n) for n in model.styles} or {"exemplar": distributions[0][0]}
        report["real_speech"] = real_speech_check(model, options.real_speech, named)
    report["targets"] = targets(report)
    if options.plots is not None:
        write_plots(report, options.plots)
    return report


# --- output ---------------------------------------------------------------------------------------------------------

def _f(value: float | None, digits: int = 2) -> str:
    """A number for the table ('-' for NaN or missing)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return f"{value:.{digits}f}"


def format_table(report: dict[str, Any]) -> str:
    """The human-readable summary printed by `gesturecast evaluate`."""
    fid = report["style_fidelity"]
    lines = [f"style fidelity: Pearson r across {fid['takes']} takes ({fid['held_out_takes']} in the held-out region "
             f"{report['region']}), generated vs ground truth; exemplar = nearest other take "
             f"(mean style distance {fid['exemplar_style_distance_mean']:.2f})",
             f"  {'statistic':<14}{'r all':>8}{'r held-out':>12}{'r outside':>11}{'r vs exemplar':>15}"
             f"{'ceiling':>9}{'truth mean':>12}{'gen mean':>10}"]
    for axis, s in fid["statistics"].items():
        lines.append(f"  {axis:<14}{_f(s['r_all']):>8}{_f(s['r_held_out']):>12}{_f(s['r_outside']):>11}"
                     f"{_f(s['r_vs_exemplar']):>15}{_f(s['r_exemplar_truth']):>9}{_f(s['mean_truth']):>12}"
                     f"{_f(s['mean_generated']):>10}")
    lines.append(f"timing (hands; BC sigma {BC_SIGMA} s)      {'all':>22}{'held-out':>22}")
    rows = [("BC generated / ground truth", lambda t: f"{_f(t.get('bc_generated'))} / {_f(t.get('bc_ground_truth'))}"),
            ("BC ratio (target >= 0.9)", lambda t: _f(t.get("bc_ratio"))),
            ("BC ground truth, other audio", lambda t: _f(t.get("bc_ground_truth_mismatched_audio"))),
            ("BC every minimum gen / truth", lambda t: "/".join(_f(v) for v in t["bc_every_minimum"].values())
             if "bc_every_minimum" in t else "-"),
            ("speed Hellinger (<= 0.15)", lambda t: _f(t.get("hellinger_hand_speed"), 3)),
            ("hand speed cm/s gen / truth", lambda t: "/".join(_f(v, 1) for v in t["hand_speed_mean"].values())
             if "hand_speed_mean" in t else "-"),
            ("accel. cm/s2 gen / truth", lambda t: "/".join(_f(v, 0) for v in t["acceleration"].values())
             if "acceleration" in t else "-"),
            ("jerk cm/s3 gen / truth", lambda t: "/".join(_f(v, 0) for v in t["jerk"].values()) if "jerk" in t else "-")]
    for label, cell in rows:
        lines.append(f"  {label:<36}{cell(report['timing']['all']):>22}{cell(report['timing']['held_out']):>22}")
    div, stab = report["diversity"], report["stability"]
    lines.append(f"diversity: {div['variations']} style samples x {div['takes']} takes: mean pairwise distance "
                 f"{_f(div['pairwise_cm'])} cm (generated vs ground truth: {_f(div['position_error_vs_truth_cm'])} cm)")
    compared = (f"minute {stab['compared_minute'] + 1} (the same audio, the test speech loops every "
                f"{stab['loop_minutes']} min)" if stab["same_audio"] else "the last minute (other audio: too short to loop)")
    lines.append(f"stability: {stab['minutes']:.0f} min closed loop x {stab['streams']} styles: finite {stab['finite']}, "
                 f"minute 1 vs {compared}: Hellinger {_f(stab['hellinger_first_same_audio'], 3)} (target <= "
                 f"{TARGET_STABILITY}); vs the last minute {_f(stab['hellinger_first_last'], 3)}")
    proj = report["style_projection"]
    lines.append("style embeddings PCA: variance " + ", ".join(_f(v) for v in proj["explained_variance"])
                 + "; |r| with PC1/PC2: " + ", ".join(f"{a} {_f(v)}" for a, v in proj["axis_abs_r_with_pc"].items()))
    real = report.get("real_speech")
    if real:
        lines.append(f"real speech ({', '.join(real['files'])}): hand speed speaking {_f(real['speaking_speed'], 1)} "
                     f"vs pauses {_f(real['silence_speed'], 1)} cm/s, ratio {_f(real['ratio'])} (target >= {TARGET_REAL_SPEECH})")
    met = report["targets"]
    flat = {**{f"r {a}": v for a, v in met["style_r_all"].items()},
            **{k: v for k, v in met.items() if isinstance(v, bool)}}
    lines.append("targets met: " + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in flat.items()))
    return "\n".join(lines)


def _json_safe(value: Any) -> Any:
    """NaN and infinities become null (strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def write_json(report: dict[str, Any], path: str | Path) -> None:
    """Write the report as strict JSON (NaN as null)."""
    from gesturecast.model.core.atomic import atomic_write

    with atomic_write(Path(path)) as stream:
        json.dump(_json_safe(report), stream, indent=1)
        stream.write("\n")


# --- plots ------------------------------------------------------------------------------------------------------------

def _ramp(values: np.ndarray) -> list[Colour]:
    """Blue (0) to red (1) colours for values in [0, 1]."""
    v = np.clip(np.asarray(values, dtype=float), 0.0, 1.0)
    return [(int(30 + 200 * x), 60, int(230 - 200 * x)) for x in v]


def plot_style_fidelity(report: dict[str, Any], path: Path) -> None:
    """Generated vs ground-truth statistic per axis, one panel each; held-out takes hollow."""
    per_take = report["style_fidelity"]["per_take"]
    held = np.array([p["in_region"] for p in per_take])
    limits, data = [], []
    for axis in AXES:
        x = np.array([p["truth"][axis] for p in per_take])
        y = np.array([p["generated"][axis] for p in per_take])
        lim = nice_limits(np.concatenate([x, y]))
        limits.append((lim, lim))
        data.append((x, y))
    canvas = Canvas(960, 520)
    for axis, panel, (x, y) in zip(AXES, panel_grid(canvas, 2, 4, limits=limits), data):
        panel.diagonal()
        panel.scatter(x[~held], y[~held], PALETTE[0])
        panel.scatter(x[held], y[held], PALETTE[3], hollow=True, radius=3)
        r = report["style_fidelity"]["statistics"][axis]["r_all"]
        panel.frame(f"{axis} r={_f(r)}", "truth", "gen")
    legend(canvas, 8, 504, [("outside region", PALETTE[0]), ("held-out region", PALETTE[3])])
    canvas.save(path)


def plot_style_projection(report: dict[str, Any], path: Path) -> None:
    """The exemplar embeddings' PCA plane, one panel per style axis, points coloured by that axis (blue 0, red 1)."""
    points = report["style_projection"]["points"]
    pc = np.array([p["pc"] for p in points])
    held = np.array([p["in_region"] for p in report["style_fidelity"]["per_take"]])
    lim = (nice_limits(pc[:, 0]), nice_limits(pc[:, 1]))
    canvas = Canvas(960, 520)
    for axis, panel in zip(AXES, panel_grid(canvas, 2, 4, limits=[lim] * len(AXES))):
        colours = _ramp(np.array([p["style"][axis] for p in points]))
        for i, colour in enumerate(colours):
            panel.scatter(pc[i:i + 1, 0], pc[i:i + 1, 1], colour, hollow=bool(held[i]), radius=3 if held[i] else 2)
        panel.frame(f"{axis} (blue 0 red 1)", "pc1", "pc2")
    canvas.save(path)


def plot_speed_profile(report: dict[str, Any], path: Path) -> None:
    """Hand-speed histograms of ground truth and generated motion (all takes, held-out takes)."""
    canvas = Canvas(720, 280)
    sections = [(k, report["timing"][k]) for k in ("all", "held_out") if "hand_speed_histogram" in report["timing"][k]]
    centres = (SPEED_EDGES[:-1] + SPEED_EDGES[1:]) / 2
    top = max(max(s["hand_speed_histogram"]["ground_truth"] + s["hand_speed_histogram"]["generated"]) for _, s in sections)
    panels = panel_grid(canvas, 1, 2, limits=[((0.0, float(SPEED_EDGES[-1])), (0.0, top * 1.05))] * 2)
    for panel, (name, section) in zip(panels, sections):
        panel.plot(centres, np.array(section["hand_speed_histogram"]["ground_truth"]), BLACK)
        panel.plot(centres, np.array(section["hand_speed_histogram"]["generated"]), PALETTE[1])
        panel.frame(f"{name} hellinger {_f(section['hellinger_hand_speed'], 3)}", "hand speed cm/s", "share")
    legend(canvas, 8, 264, [("ground truth", BLACK), ("generated", PALETTE[1])])
    canvas.save(path)


def plot_stability(report: dict[str, Any], path: Path) -> None:
    """Mean hand speed per minute of each closed-loop stream, and the worst stream's first vs compared minute histogram."""
    stab = report["stability"]
    curves = np.array(stab["hand_speed_per_minute"])
    worst = int(np.argmax(stab["hellinger_per_stream"]))
    first, last = np.array(stab["first_minute_histogram"][worst]), np.array(stab["compared_minute_histogram"][worst])
    minutes = np.arange(1, curves.shape[1] + 1, dtype=float)
    canvas = Canvas(720, 280)
    left, right = panel_grid(canvas, 1, 2, limits=[((0.0, max(minutes[-1], 1.0)), nice_limits(curves)),
                                                   ((0.0, float(SPEED_EDGES[-1])), (0.0, max(first.max(), last.max()) * 1.05))])
    for i, curve in enumerate(curves):
        left.plot(minutes, curve, PALETTE[i % len(PALETTE)])
        left.scatter(minutes, curve, PALETTE[i % len(PALETTE)], radius=1)
    left.frame("hand speed per minute", "minute", "cm/s")
    centres = (SPEED_EDGES[:-1] + SPEED_EDGES[1:]) / 2
    right.plot(centres, first, GREY)
    right.plot(centres, last, PALETTE[3])
    right.frame(f"stream {worst} hellinger {_f(stab['hellinger_first_same_audio'], 3)}", "hand speed cm/s", "share")
    legend(canvas, 8, 264, [("first minute", GREY), (f"minute {stab['compared_minute'] + 1}", PALETTE[3])])
    canvas.save(path)


PLOTS = {"style_fidelity.png": plot_style_fidelity, "style_pca.png": plot_style_projection,
         "speed_profile.png": plot_speed_profile, "stability.png": plot_stability}


def write_plots(report: dict[str, Any], folder: str | Path) -> list[Path]:
    """Write every plot of PLOTS into `folder` (created); returns the paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, plot in PLOTS.items():
        plot(report, folder / name)
        paths.append(folder / name)
    return paths
