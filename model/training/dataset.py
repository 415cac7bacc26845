"""The prepared-data format (a JSON manifest plus one compact .npz shard per take) and the sampler
of training windows: a target window of T frames and a style clip from the same take (containing it, or elsewhere)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gesturecast.model.core.errors import InputFileError
from gesturecast.model.core.json_file import read_json

MANIFEST = "manifest.json"
FORMAT = "gesturecast-prepared"
VERSION = 1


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
        takes = []
        for entry in manifest["takes"]:
            shard = root / entry["shard"]
            try:
                with np.load(shard) as arrays:
                    audio, motion = arrays["audio"], arrays["motion"]
            except (OSError, KeyError, ValueError) as exc:
                raise InputFileError(shard, f"unreadable shard: {exc}") from None
            segments = tuple((int(a), int(b)) for a, b in entry["segments"])
            takes.append(Take(entry["name"], entry["style"], audio, motion, segments))
        if not takes:
            raise InputFileError(path, "the dataset holds no takes")
        return cls(root, manifest, tuple(takes))

    @property
    def styles(self) -> list[str]:
        """Style labels in first-seen order."""
        return list(dict.fromkeys(t.style for t in self.takes))


def write_manifest(root: Path, manifest: dict[str, Any]) -> None:
    """Write the manifest with the format tag (the caller renames the whole folder into place)."""
    (root / MANIFEST).write_text(json.dumps({"format": FORMAT, "version": VERSION, **manifest}, indent=1))


class WindowSampler:
    """Draws training batches: takes and window starts uniformly over all valid windows, the style clip
    a random length M in [style_min, style_max] (capped by the segment) that contains the window, or with
    `style_clip="elsewhere"` lies in the same segment without overlapping it (containing it when the segment
    has no room): then the style code can only carry what the whole take shares, its style, not the
    window's content, as with an exemplar from another take at inference."""

    def __init__(self, data: PreparedData, window: int, style_min: int, style_max: int,
                 audio_norm: Any, motion_norm: Any, seed: int, style_clip: str = "containing") -> None:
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
            style.append(take.motion[clip:clip + m])
        stack = lambda xs: torch.from_numpy(np.stack(xs)).float()
        return {
            "audio": self.audio_norm.apply(stack(audio)),
            "motion": self.motion_norm.apply(stack(motion)),
            "prev": self.motion_norm.apply(stack(prev)),
            "style": self.motion_norm.apply(stack(style)),
        }
