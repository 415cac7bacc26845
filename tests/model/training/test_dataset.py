"""The training-window sampler: where the target window and its style clip come from."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gesturecast.model.features.motion_features import Normalizer
from gesturecast.model.training.dataset import PreparedData, Take, WindowSampler

WINDOW, STYLE_MIN, STYLE_MAX = 16, 16, 24


def _data(segments: tuple[tuple[int, int], ...], frames: int = 400) -> PreparedData:
    """One take whose pose feature 0 is the frame index, so a sampled clip tells where it came from."""
    motion = np.zeros((frames, 2))
    motion[:, 0] = np.arange(frames)
    take = Take("t", "neutral", np.zeros((frames, 3)), motion, segments)
    return PreparedData(Path("."), {}, (take,))


def _sampler(data: PreparedData, style_clip: str) -> WindowSampler:
    identity = Normalizer(np.zeros(2), np.ones(2))
    return WindowSampler(
        data, WINDOW, STYLE_MIN, STYLE_MAX, Normalizer(np.zeros(3), np.ones(3)), identity, seed=0, style_clip=style_clip
    )


def _spans(batch: dict) -> list[tuple[int, int, int, int]]:
    """(window start, window end, clip start, clip end) per row."""
    window, clip = batch["motion"][..., 0].numpy(), batch["style"][..., 0].numpy()
    return [(int(w[0]), int(w[-1]) + 1, int(c[0]), int(c[-1]) + 1) for w, c in zip(window, clip)]


def test_containing_clips_hold_the_window() -> None:
    for start, end, lo, hi in _spans(_sampler(_data(((0, 400),)), "containing").sample(64)):
        assert lo <= start and end <= hi and STYLE_MIN <= hi - lo <= STYLE_MAX


def test_elsewhere_clips_never_overlap_the_window_and_stay_in_the_segment() -> None:
    spans = _spans(_sampler(_data(((10, 390),)), "elsewhere").sample(256))
    for start, end, lo, hi in spans:
        assert hi <= start or lo >= end
        assert 10 <= lo and hi <= 390
    assert any(hi <= start for start, _, _, hi in spans) and any(lo >= end for _, end, lo, _ in spans)


def test_elsewhere_falls_back_to_containing_when_the_segment_has_no_room() -> None:
    # a 36-frame segment: a 16-frame window after its first frame leaves at most 19 frames on either side
    sampler = _sampler(_data(((100, 136),)), "elsewhere")
    sampler.style_min = sampler.style_max = 24
    for start, end, lo, hi in _spans(sampler.sample(32)):
        assert lo <= start and end <= hi
