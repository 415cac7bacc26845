"""How long `gesturecast bench` measures each figure: the full run, or `--quick`'s smoke test."""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class BenchSettings:
    """How long to measure: per-frame iterations, warm-up frames, seconds per batch size, offline audio."""

    frames: int = 600
    warmup: int = 60
    batch_seconds: float = 1.5
    batch_min_iterations: int = 20
    offline_seconds: float = 20.0
    avatar_frames: int = 300  # 10 s of frames per batch size: p99 is then the 3rd-worst frame, not the worst
    avatar_warmup: int = 10
    quick: bool = False

    @classmethod
    def quick_settings(cls) -> BenchSettings:
        """A smoke-test run: every figure, few iterations (not for reporting)."""
        return cls(
            frames=30,
            warmup=5,
            batch_seconds=0.05,
            batch_min_iterations=3,
            offline_seconds=2.0,
            avatar_frames=4,
            avatar_warmup=2,
            quick=True,
        )
