"""The prepared-data format (a JSON manifest plus one compact .npz shard per take) and the sampler
of training windows: a target window of T frames and a style clip from the same take (containing it, or elsewhere).
Loading validates the folder (manifest fields, shard arrays, segments), so a damaged one is one line naming the file."""

from __future__ import annotations

import json
import math
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.core.json_file import read_json
from gesturecast.model.features.motion_features import FeatureLayout
from gesturecast.model.geometry.skeleton import Skeleton
from gesturecast.model.nets.checkpoint import MAX_FPS, MIN_FPS

MANIFEST = "manifest.json"
FORMAT = "gesturecast-prepared"
VERSION = 1
REQUIRED = ("fps", "skeleton", "full_skeleton", "layout", "normalizers", "world_scales", "takes")


@dataclass(frozen=True)
class Take:
    """One prepared take: speech features and pose features on the same 30 fps frames, and the
    [start, end) frame ranges of its kept speech segments."""

    name: str
    style: str
    audio: np.ndarray
    motion: np.ndarray
    segments: tuple[tuple[int, int], ...]


@dataclass(frozen=True)
class PreparedData:
    """A prepared dataset: its manifest and its takes."""

    root: Path
    manifest: dict[str, Any]
    takes: tuple[Take, ...]

    @classmethod
    def load(cls, root: str | Path) -> PreparedData:
        """Read a folder written by `gesturecast prepare`; errors name the file."""
        root = Path(root)
        path = root / MANIFEST
        if not path.is_file():
            raise InputFileError(root, f"not a prepared dataset (no {MANIFEST}; run `gesturecast prepare` first)")
        manifest = read_json(path)
        if not isinstance(manifest, dict):
            raise InputFileError(path, "not a manifest (expected a JSON object)")
        if manifest.get("format") != FORMAT or manifest.get("version") != VERSION:
            raise InputFileError(path, f"not a {FORMAT} v{VERSION} manifest")
        widths = _check_manifest(path, manifest)
        takes = tuple(_load_take(root, path, i, entry, widths) for i, entry in enumerate(manifest["takes"]))
        return cls(root, manifest, takes)

    @property
    def styles(self) -> list[str]:
        """Style labels in first-seen order."""
        return list(dict.fromkeys(t.style for t in self.takes))


def _is_number(value: Any) -> bool:
    """Whether `value` is a finite JSON number (not a boolean or text)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _statistics(path: Path, part: str, stats: Any) -> int:
    """The width of a normaliser whose mean and std are equally long lists of finite numbers, std > 0."""
    try:
        mean, std = (np.asarray(stats[key], dtype=np.float64) for key in ("mean", "std"))
    except (KeyError, TypeError, ValueError):
        raise InputFileError(path, f"normalizers.{part} needs mean and std lists of numbers") from None
    if mean.ndim != 1 or mean.shape != std.shape or not (np.isfinite(mean).all() and np.isfinite(std).all()):
        raise InputFileError(path, f"normalizers.{part}: mean and std must be equally long lists of finite numbers")
    if not (std > 0).all():
        raise InputFileError(path, f"normalizers.{part}.std holds a zero or negative value")
    return len(mean)


def _check_manifest(path: Path, manifest: dict[str, Any]) -> tuple[int, int]:
    """Validate the manifest's fields; returns the (audio, motion) feature widths every shard must have."""
    missing = [key for key in REQUIRED if key not in manifest]
    if missing:
        raise InputFileError(path, f"manifest lacks {', '.join(missing)}")
    fps = manifest["fps"]
    if not (_is_number(fps) and MIN_FPS <= fps <= MAX_FPS):
        raise InputFileError(path, f"fps is {fps!r}: expected a number from {MIN_FPS:g} to {MAX_FPS:g}")
    if not isinstance(manifest["takes"], list) or not manifest["takes"]:
        raise InputFileError(path, "takes must be a non-empty list (the dataset holds no takes)")
    try:
        layout = FeatureLayout.from_dict(manifest["layout"])
        joints = [Skeleton.from_dict(manifest[key]).num_joints for key in ("skeleton", "full_skeleton")]
    except (GesturecastError, AttributeError, KeyError, TypeError, ValueError, IndexError) as exc:
        raise InputFileError(path, f"invalid layout or skeleton: {str(exc).splitlines()[0]}") from None
    if joints[0] != layout.num_joints:
        raise InputFileError(path, f"layout has {layout.num_joints} joints, the skeleton {joints[0]}")
    scales = manifest["world_scales"]
    if not (
        isinstance(scales, dict) and all(_is_number(scales.get(k)) and scales[k] > 0 for k in ("position", "velocity"))
    ):
        raise InputFileError(path, "world_scales needs positive position and velocity numbers")
    normalizers = manifest["normalizers"]
    if not isinstance(normalizers, dict):
        raise InputFileError(path, "normalizers must be an object with audio and motion statistics")
    audio, motion = (_statistics(path, part, normalizers.get(part)) for part in ("audio", "motion"))
    if motion != layout.dim:
        raise InputFileError(path, f"normalizers.motion has {motion} values, the layout {layout.dim} features")
    return audio, motion


def _load_take(root: Path, manifest: Path, index: int, entry: Any, widths: tuple[int, int]) -> Take:
    """One take of the manifest: its entry's fields, its shard's arrays (finite, of the manifest's widths,
    equally long) and its segments (non-empty, inside the shard's frames)."""
    if not (
        isinstance(entry, dict)
        and all(isinstance(entry.get(k), str) for k in ("name", "style", "shard"))
        and isinstance(entry.get("segments"), list)
    ):
        raise InputFileError(manifest, f"takes[{index}] needs name, style, shard (text) and segments (a list)")
    name, shard = entry["name"], root / entry["shard"]
    if not shard.resolve().is_relative_to(root.resolve()):
        raise InputFileError(manifest, f"take {name!r}: shard {entry['shard']!r} lies outside the dataset folder")
    if not shard.is_file():  # missing, or a FIFO or device that np.load would block on or read forever
        raise InputFileError(shard, "shard missing or not a regular file")
    try:
        with np.load(shard) as arrays:
            audio, motion = arrays["audio"], arrays["motion"]
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise InputFileError(shard, f"unreadable shard (truncated or damaged?): {exc}") from None
    for array, width, what in ((audio, widths[0], "audio"), (motion, widths[1], "motion")):
        if array.ndim != 2 or array.shape[1] != width or not np.issubdtype(array.dtype, np.floating):
            raise InputFileError(
                shard, f"{what} is {array.dtype} {list(array.shape)}, expected (frames, {width}) floats"
            )
        if not np.isfinite(array).all():
            raise InputFileError(shard, f"{what} holds NaN or infinite values")
    if len(audio) != len(motion):
        raise InputFileError(shard, f"audio has {len(audio)} frames, motion {len(motion)}")
    segments = entry["segments"]
    for segment in segments:
        if not (
            isinstance(segment, list)
            and len(segment) == 2
            and all(type(v) is int for v in segment)
            and 0 <= segment[0] < segment[1] <= len(motion)
        ):
            raise InputFileError(
                manifest,
                f"take {name!r}: segment {segment!r} is not [start, end) whole frames "
                f"with 0 <= start < end <= {len(motion)}",
            )
    if not segments:
        raise InputFileError(manifest, f"take {name!r} has no segments")
    return Take(name, entry["style"], audio, motion, tuple((a, b) for a, b in segments))


def write_manifest(root: Path, manifest: dict[str, Any]) -> None:
    """Write the manifest with the format tag (the caller renames the whole folder into place)."""
    (root / MANIFEST).write_text(json.dumps({"format": FORMAT, "version": VERSION, **manifest}, indent=1))


class WindowSampler:
    """Draws training batches: takes and window starts uniformly over all valid windows, the style clip
    a random length M in [style_min, style_max] (capped by the segment) that contains the window, or with
    `style_clip="elsewhere"` lies in the same segment without overlapping it (containing it when the segment
    has no room): then the style code can only carry what the whole take shares, its style, not the
    window's content, as with an exemplar from another take at inference."""

    def __init__(
        self,
        data: PreparedData,
        window: int,
        style_min: int,
        style_max: int,
        audio_norm: Any,
        motion_norm: Any,
        seed: int,
        style_clip: str = "containing",
    ) -> None:
        self.window, self.style_min, self.style_max = window, style_min, style_max
        self.elsewhere = style_clip == "elsewhere"
        self.data = data
        self.audio_norm, self.motion_norm = audio_norm, motion_norm
        # one row per segment long enough for a window (+1 frame: the pose before it seeds the generator)
        rows = [(ti, a, b) for ti, take in enumerate(data.takes) for a, b in take.segments if b - a > window]
        if not rows:
            raise InputFileError(data.root, f"no speech segment is longer than the training window ({window} frames)")
        self.rows = np.array(rows, dtype=np.int64)
        self.weights = (self.rows[:, 2] - self.rows[:, 1] - window).astype(np.float64)
        self.weights /= self.weights.sum()
        self.rng = np.random.default_rng(seed)

    def state(self) -> dict[str, Any]:
        """The RNG state, for exact resumption."""
        return self.rng.bit_generator.state

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore the RNG state saved by `state()`."""
        self.rng.bit_generator.state = state

    def _elsewhere(self, a: int, b: int, start: int, end: int, m: int) -> int | None:
        """Start of an m-frame clip in segment [a, b) that ends by `start` or begins at `end` (uniform over
        all of them), None when there is none."""
        before = max(0, start - m - a + 1)  # clip starts a .. start - m
        after = max(0, b - m - end + 1)  # clip starts end .. b - m
        if before + after == 0:
            return None
        k = int(self.rng.integers(before + after))
        return a + k if k < before else end + k - before

    def sample(self, batch: int) -> dict[str, torch.Tensor]:
        """A batch of normalised tensors: audio (B,T,81), motion (B,T,D), previous pose (B,D), style (B,M,D)."""
        picks = self.rows[self.rng.choice(len(self.rows), size=batch, p=self.weights)]
        seg_len = int((picks[:, 2] - picks[:, 1]).min())
        m = int(min(self.rng.integers(self.style_min, self.style_max + 1), seg_len))
        m = max(m, min(self.window, seg_len))
        audio, motion, prev, style = [], [], [], []
        for ti, a, b in picks:
            take = self.data.takes[ti]
            start = int(self.rng.integers(a + 1, b - self.window + 1))
            end = start + self.window
            clip = self._elsewhere(a, b, start, end, m) if self.elsewhere else None
            if clip is None:
                clip = int(self.rng.integers(max(a, end - m), min(start, b - m) + 1))
            audio.append(take.audio[start:end])
            motion.append(take.motion[start:end])
            prev.append(take.motion[start - 1])
            style.append(take.motion[clip : clip + m])

        def stack(xs: list[np.ndarray]) -> torch.Tensor:
            return torch.from_numpy(np.stack(xs)).float()

        return {
            "audio": self.audio_norm.apply(stack(audio)),
            "motion": self.motion_norm.apply(stack(motion)),
            "prev": self.motion_norm.apply(stack(prev)),
            "style": self.motion_norm.apply(stack(style)),
        }
