"""The monitor's statistics: gaps, late and repeated frames, restarts, delay, jitter and the faster-than-real-time
note, from frames made here (no stream, no socket)."""

from __future__ import annotations

import pytest

from gesturecast.stream.tools.monitor import FrameArrival, MonitorStats


def arrivals(frames: list[FrameArrival]) -> MonitorStats:
    stats = MonitorStats()
    for frame in frames:
        stats.add(frame)
    return stats


def _timed(indices: list[int], late_ms: dict[int, float] | None = None) -> list[FrameArrival]:
    """Frames at 30 fps arriving with a 5 ms transit, plus `late_ms` extra for some indices."""
    late_ms = late_ms or {}
    return [
        FrameArrival(i, i / 30.0, 100.0 + i / 30.0 + 0.005 + late_ms.get(i, 0.0) / 1000, 2, 800, 500, 24)
        for i in indices
    ]


def test_stats_gaps_late_restarts_and_delay():
    # frame 10 is 25 ms late, 20 is lost, 15 comes twice
    summary = arrivals(_timed([*range(0, 20), 15, *range(21, 40)], {10: 25.0})).summary("raw OSC", "test", 2.0)
    assert (summary.gaps, summary.missing, summary.late, summary.restarts) == (1, 1, 1, 0)
    assert summary.delay_p50 == pytest.approx(0.0, abs=1e-6) and summary.delay_max == pytest.approx(25.0, abs=1e-6)
    assert summary.jitter == pytest.approx(50.0 / 39, rel=1e-6)  # 25 ms up and down over 40 frames
    assert summary.stream_fps == pytest.approx(30.0) and summary.speed == pytest.approx(1.0, rel=1e-3)
    # 3..6 lost, then 5 arrives late: the gap splits in two; 3 and 4 then close one, 6 the other
    stats = arrivals(_timed([0, 1, 2, 7, 5]))
    assert (stats.gaps, stats.missing, stats.late) == (2, 3, 0)
    stats = arrivals(_timed([0, 1, 2, 7, 5, 3, 4, 6]))
    assert (stats.gaps, stats.missing, stats.late) == (0, 0, 0)
    stats = arrivals(_timed([*range(0, 500), 0, 1, 2]))
    assert (stats.restarts, stats.gaps, stats.late) == (1, 0, 0)
    line = MonitorStats().window_line(1.0, 1.0, "VMC")
    assert "no frames" in line
    fast = arrivals([FrameArrival(i, i / 30.0, 100.0 + i / 3000.0, 1, 10, 10, 1) for i in range(50)])
    assert "faster than the clock" in fast.summary("WebSocket", "test", 1.0).text()
    assert "faster than the clock" in fast.window_line(1.0, 1.0, "WebSocket")
