"""The monitor's numbers: frame rate, delay, jitter, gaps and datagram sizes, a line a second and a summary.

What "delay" means. No transport carries the sender's wall clock, only each frame's stream time: seconds of
audio since the stream started (raw OSC: the `f` after the frame index in every message; VMC: /VMC/Ext/T;
WebSocket: the frame header's time). The monitor takes transit = arrival on its own monotonic clock − stream
time and reports delay = transit − the smallest transit seen so far, i.e. how much later than the
least-delayed frame each frame arrived: pacing and generation bursts, scheduling and socket queueing. The
constant part (audio block buffering, model step) is invisible to a receiver; `gesturecast stream` prints
it. Jitter is the mean |Δtransit| of consecutive frames (RFC 3550's D), 0 for a perfect 30 fps clock. When
stream time runs faster than the clock (a `--fast` replay) delays mean nothing and the report says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gesturecast.stream.tools.monitor.frames import RESTART_BACKWARDS, FrameArrival
from gesturecast.stream.wire.osc_publisher import MAX_DATAGRAM

FASTER_THAN_REALTIME = 1.25  # stream time per wall second above which delays are not reported


def delays_ms(times: np.ndarray, arrivals: np.ndarray, base: float) -> np.ndarray:
    """Delay of each frame beyond the least-delayed one, ms: (arrival − stream time − base) for finite times."""
    transit = arrivals - times
    return (transit[np.isfinite(transit)] - base) * 1000.0


def jitter_ms(times: np.ndarray, arrivals: np.ndarray) -> float:
    """Mean |Δtransit| of consecutive frames, ms (NaN with fewer than two timed frames)."""
    transit = arrivals - times
    transit = transit[np.isfinite(transit)]
    return float(np.mean(np.abs(np.diff(transit))) * 1000.0) if len(transit) > 1 else math.nan


def speed_ratio(times: np.ndarray, arrivals: np.ndarray) -> float:
    """Stream seconds per wall second over these frames (1 for real time; NaN when unknown)."""
    finite = np.isfinite(times)
    if finite.sum() < 2:
        return math.nan
    wall = arrivals[finite][-1] - arrivals[finite][0]
    return float((times[finite][-1] - times[finite][0]) / wall) if wall > 0 else math.inf


@dataclass
class MonitorSummary:
    """What the monitor saw, printed on exit."""

    transport: str
    source: str
    seconds: float = 0.0
    frames: int = 0
    incomplete: int = 0
    undecodable: int = 0
    foreign: int = 0
    fps: float = math.nan  # frames per second of arrival
    stream_fps: float = math.nan  # frames per second of stream time
    first_index: int = -1
    last_index: int = -1
    missing: int = 0
    gaps: int = 0
    late: int = 0
    restarts: int = 0
    speed: float = math.nan
    delay_p50: float = math.nan
    delay_p99: float = math.nan
    delay_max: float = math.nan
    jitter: float = math.nan
    datagrams_per_frame: float = math.nan
    bytes_per_frame: float = math.nan
    largest: int = 0
    oversize: int = 0
    joints: int = 0
    names: tuple[str, ...] = ()
    style: str = ""
    notes: list[str] = field(default_factory=list)
    plot_error: str = ""  # why the requested plot could not be written

    def text(self) -> str:
        """The multi-line summary."""
        lines = [f"monitor summary: {self.transport} from {self.source}, {self.seconds:.1f} s"]
        if self.frames == 0:
            return "\n".join(lines + ["  no frames received"] + [f"  {note}" for note in self.notes])
        lines += [
            f"  frames {self.frames} (indices {self.first_index}..{self.last_index}), incomplete {self.incomplete}, "
            f"undecodable {self.undecodable}, foreign {self.foreign}",
            f"  rate {self.fps:.1f} fps received, {self.stream_fps:.1f} fps of stream time",
            f"  gaps {self.gaps} ({self.missing} frames missing), late or repeated {self.late}, "
            f"restarts {self.restarts}",
            "  " + _delay_text(self.speed, self.delay_p50, self.delay_p99, self.jitter, self.delay_max),
            f"  {_wire_word(self.transport)} {self.datagrams_per_frame:.2f} per frame, {self.bytes_per_frame:.0f} B "
            f"per frame, largest {self.largest} B"
            + ("" if self.transport == "WebSocket" else f" ({self.oversize} over {MAX_DATAGRAM} B)"),
            f"  {self.joints} {'bones' if self.transport == 'VMC' else 'joints'} per frame"
            + (f" ({', '.join(self.names[:6])}{' ...' if len(self.names) > 6 else ''})" if self.names else "")
            + (f", style {self.style}" if self.style else ""),
        ]
        return "\n".join(lines + [f"  {note}" for note in self.notes])


def _wire_word(transport: str) -> str:
    """What one unit on the wire is called for a transport."""
    return "messages" if transport == "WebSocket" else "datagrams"


def _delay_text(speed: float, p50: float, p99: float, jitter: float, worst: float = math.nan) -> str:
    """The delay part of a report line; explains itself when delays cannot be measured."""
    if math.isfinite(speed) and speed > FASTER_THAN_REALTIME:
        return f"stream time runs {speed:.1f}x faster than the clock (a --fast replay?): delay not measured"
    if not math.isfinite(p50):
        return "delay unknown (no stream time)"
    text = f"delay p50 {p50:.1f} p99 {p99:.1f}"
    text += f" max {worst:.1f} ms" if math.isfinite(worst) else " ms"
    return text + f", jitter {jitter:.1f} ms"


class MonitorStats:
    """Accumulates frames; reports a one-line window (since the previous line) and the whole-run summary."""

    def __init__(self) -> None:
        self._columns: dict[str, list[float]] = {
            key: [] for key in ("index", "time", "arrival", "datagrams", "size", "largest")
        }
        self.incomplete = self.gaps = self.missing = self.late = self.restarts = 0
        self.joints = 0
        self._expected: int | None = None
        self._holes: set[int] = set()  # recent missing indices, which a late frame may still fill
        self._base = math.inf
        self._window = (0, 0, 0)  # frames, gaps, missing at the start of the window

    @property
    def frames(self) -> int:
        """Frames received so far (complete or not)."""
        return len(self._columns["index"])

    def add(self, frame: FrameArrival) -> None:
        """Count one frame."""
        self._count_index(frame.index)
        self.incomplete += not frame.complete
        self.joints = max(self.joints, frame.joints)
        for key, value in (
            ("index", frame.index),
            ("time", frame.time),
            ("arrival", frame.arrival),
            ("datagrams", frame.datagrams),
            ("size", frame.size),
            ("largest", frame.largest),
        ):
            self._columns[key].append(value)
        if math.isfinite(frame.time):
            self._base = min(self._base, frame.arrival - frame.time)

    def _count_index(self, index: int) -> None:
        """Update the missing, gap (runs of missing frames), late and restart counters for a frame index.

        A frame that arrives after a later one fills its hole (a reordered or a pushed-out incomplete frame):
        it is no longer missing, and the gap it was in shrinks, closes or splits in two."""
        expected = self._expected
        if expected is not None and (index < expected - RESTART_BACKWARDS or (index == 0 and expected > 1)):
            self.restarts += 1
            self._holes.clear()
        elif expected is not None and index > expected:
            self.gaps += 1
            self.missing += index - expected
            self._holes.update(range(max(expected, index - RESTART_BACKWARDS), index))
        elif expected is not None and index < expected:
            if index in self._holes:
                self._holes.discard(index)
                self.missing -= 1
                self.gaps += ((index - 1) in self._holes and (index + 1) in self._holes) - (
                    (index - 1) not in self._holes and (index + 1) not in self._holes
                )
            else:
                self.late += 1
            return
        self._expected = index + 1
        if len(self._holes) > RESTART_BACKWARDS:
            self._holes = {hole for hole in self._holes if hole >= index - RESTART_BACKWARDS}

    def _arrays(self, start: int = 0) -> dict[str, np.ndarray]:
        """The recorded columns from frame `start` on, as float arrays."""
        return {key: np.asarray(values[start:], dtype=float) for key, values in self._columns.items()}

    def window_line(self, elapsed: float, interval: float, transport: str) -> str:
        """One status line about the frames since the previous call (covering `interval` wall seconds)."""
        start, gaps, missing = self._window
        self._window = (self.frames, self.gaps, self.missing)
        head = f"[{elapsed:6.1f} s] {transport:<9}"
        if self.frames == start:
            return f"{head} no frames"
        columns = self._arrays(start)
        times, arrivals = columns["time"], columns["arrival"]
        delays = delays_ms(times, arrivals, self._base)
        p50, p99 = np.percentile(delays, [50, 99]) if len(delays) else (math.nan, math.nan)
        count = self.frames - start
        return (
            f"{head} {count / interval:5.1f} fps  frame {int(columns['index'][-1])}  "
            f"gaps {self.gaps - gaps} ({self.missing - missing} missing)  "
            f"{_delay_text(speed_ratio(times, arrivals), p50, p99, jitter_ms(times, arrivals))}  "
            f"{columns['datagrams'].mean():.1f} {_wire_word(transport)}/frame "
            f"{columns['size'].mean():.0f} B, max {int(columns['largest'].max())} B"
        )

    def summary(self, transport: str, source: str, seconds: float) -> MonitorSummary:
        """The whole run."""
        result = MonitorSummary(
            transport,
            source,
            seconds=seconds,
            frames=self.frames,
            incomplete=self.incomplete,
            missing=self.missing,
            gaps=self.gaps,
            late=self.late,
            restarts=self.restarts,
            joints=self.joints,
        )
        if self.frames == 0:
            return result
        columns = self._arrays()
        times, arrivals, indices = columns["time"], columns["arrival"], columns["index"]
        span = arrivals[-1] - arrivals[0]
        result.fps = (self.frames - 1) / span if span > 0 else math.nan
        steps = np.diff(times) / np.where(np.diff(indices) == 0, np.nan, np.diff(indices))
        steps = steps[np.isfinite(steps) & (steps > 0)]
        result.stream_fps = 1.0 / float(np.median(steps)) if len(steps) else math.nan
        result.first_index, result.last_index = int(indices[0]), int(indices[-1])
        result.speed = speed_ratio(times, arrivals)
        delays = delays_ms(times, arrivals, self._base)
        if len(delays):
            result.delay_p50, result.delay_p99 = (float(v) for v in np.percentile(delays, [50, 99]))
            result.delay_max = float(delays.max())
        result.jitter = jitter_ms(times, arrivals)
        result.datagrams_per_frame = float(columns["datagrams"].mean())
        result.bytes_per_frame = float(columns["size"].mean())
        result.largest = int(columns["largest"].max())
        result.oversize = int((columns["largest"] > MAX_DATAGRAM).sum())
        return result
