"""The microphone's capture side, shared by the audio callback and the reader: a bounded preallocated ring
of callback chunks and the mapping from PortAudio's stream clock to time.monotonic()."""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

#: Capture times further than this before the callback are treated as bogus host-API stamps (s).
_MAX_CAPTURE_AGE_S = 1.0


class StreamClock:
    """Maps PortAudio stream-clock stamps to time.monotonic(), for one stream.

    The offset between the clocks is estimated as (monotonic now − currentTime) at each callback;
    a callback that waited (for the GIL, the scheduler) only makes that larger, so the estimate is
    the running minimum, allowed to rise by `drift` s per s so a slowly drifting clock is followed.
    Host APIs that report 0 (or stamps outside the last second) fall back to the callback's own
    time minus the block's duration.
    """

    def __init__(self, drift: float = 1e-3) -> None:
        self.drift = drift
        self._offset = np.inf
        self._last_now = 0.0

    def capture_time(self, now: float, adc_time: float, current_time: float, frames: int, rate: float) -> float:
        """Monotonic capture time of a callback block's first sample."""
        latest = now - frames / rate
        if adc_time <= 0.0 or current_time <= 0.0:
            return latest
        self._offset = min(now - current_time, self._offset + (now - self._last_now) * self.drift)
        self._last_now = now
        first = adc_time + self._offset
        return first if now - _MAX_CAPTURE_AGE_S <= first <= latest else latest


@dataclass(frozen=True, slots=True)
class CapturedChunk:
    """One callback's samples as popped from the ring: frames lost just before it, samples, first-sample time."""

    gap: int
    samples: np.ndarray
    capture_time: float


class CaptureRing:
    """Bounded single-producer/single-consumer ring for the audio callback: preallocated, copy-only pushes.

    A push that does not fit (samples or chunk slots full) is dropped and counted, never blocks; the
    lock guards only the counter updates, never a copy.
    """

    def __init__(self, frames: int, chunks: int) -> None:
        self._data = np.zeros(max(1, frames), dtype=np.float32)
        self._starts = np.zeros(max(1, chunks), dtype=np.int64)
        self._lengths = np.zeros(max(1, chunks), dtype=np.int64)
        self._gaps = np.zeros(max(1, chunks), dtype=np.int64)
        self._times = np.zeros(max(1, chunks), dtype=np.float64)
        self._lock = threading.Lock()
        self._written = self._read = 0
        self._chunks_written = self._chunks_read = 0
        self._pending_gap = 0
        self.overflows = 0
        self.dropped_frames = 0

    @property
    def capacity(self) -> int:
        """How many samples the ring holds."""
        return self._data.shape[0]

    def note_overflow(self) -> None:
        """Count an overflow the device itself reported (samples lost before they reached us)."""
        self.overflows += 1

    def push(self, block: np.ndarray, capture_time: float) -> bool:
        """Copy a (frames,) or (frames, channels) block in (channels averaged); False if it was dropped."""
        frames, capacity, slots = block.shape[0], self._data.shape[0], self._starts.shape[0]
        with self._lock:
            free = capacity - (self._written - self._read)
            free_slots = slots - (self._chunks_written - self._chunks_read)
            start = self._written
        if frames > free or free_slots == 0:
            self.overflows += 1
            self.dropped_frames += frames
            self._pending_gap += frames
            return False
        offset = start % capacity
        head = min(frames, capacity - offset)
        _mix_into(block[:head], self._data[offset : offset + head])
        _mix_into(block[head:], self._data[: frames - head])
        slot = self._chunks_written % slots
        self._starts[slot], self._lengths[slot] = start, frames
        self._gaps[slot], self._times[slot] = self._pending_gap, capture_time
        self._pending_gap = 0
        with self._lock:
            self._written += frames
            self._chunks_written += 1
        return True

    def pop(self) -> list[CapturedChunk]:
        """Take every complete chunk out of the ring, oldest first (consumer side; allocates copies)."""
        with self._lock:
            first, last = self._chunks_read, self._chunks_written
        capacity, slots = self._data.shape[0], self._starts.shape[0]
        chunks = []
        for k in range(first, last):
            slot = k % slots
            offsets = (self._starts[slot] + np.arange(self._lengths[slot])) % capacity
            chunks.append(CapturedChunk(int(self._gaps[slot]), self._data[offsets], float(self._times[slot])))
        consumed = sum(len(c.samples) for c in chunks)
        with self._lock:
            self._read += consumed
            self._chunks_read = last
        return chunks


def _mix_into(block: np.ndarray, out: np.ndarray) -> None:
    """Write a block's mono mix into `out` without allocating (first channel copied when mono)."""
    if block.ndim == 1:
        out[:] = block
    elif block.shape[1] == 1:
        out[:] = block[:, 0]
    else:
        np.mean(block, axis=1, out=out)
