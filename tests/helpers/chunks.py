"""Feeding several streams at once in tests: each clip in chunks of its own cycle of sizes."""

from __future__ import annotations

import numpy as np


def next_chunks(clips: list[np.ndarray], sizes: list[list[int]], starts: list[int], call: int) -> list[np.ndarray]:
    """The next chunk of each clip, of size sizes[k][call % len(sizes[k])]; advances `starts` in place."""
    chunks = []
    for k, clip in enumerate(clips):
        size = sizes[k][call % len(sizes[k])]
        chunks.append(clip[starts[k] : starts[k] + size])
        starts[k] += size
    return chunks
