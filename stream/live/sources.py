"""Live audio sources: a microphone (sounddevice) and a WAV file replayed in real time or as fast as possible.

Both hand out 16 kHz mono float32 `AudioBlock`s stamped on the time.monotonic() clock with the
instant their last sample was captured (microphone) or was due (replay), so latency can be measured
downstream. sounddevice is imported only when a microphone is opened.
"""

from __future__ import annotations

import functools
import logging
import sys
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.audio_io import MODEL_SR, StreamResampler, load_audio
from gesturecast.stream.live import devices
from gesturecast.stream.live.capture import CaptureRing, StreamClock

_log = logging.getLogger(__name__)

#: How often a waiting `MicSource.read` wakes up to check the stream's health (s).
_POLL_S = 0.05


@dataclass(frozen=True, slots=True)
class AudioBlock:
    """Consecutive 16 kHz mono samples, the monotonic time their last sample was captured, and their position."""

    samples: np.ndarray
    arrival_time: float
    start_sample: int

    @property
    def end_sample(self) -> int:
        """Index one past the block's last sample in the source's 16 kHz stream."""
        return self.start_sample + len(self.samples)


class AudioSource(ABC):
    """A source of 16 kHz AudioBlocks; use as a context manager so the device or file is released."""

    sample_rate: int = MODEL_SR

    @abstractmethod
    def read(self, timeout: float | None = None) -> AudioBlock | None:
        """The next block, or None when none came within `timeout` seconds or the source has ended."""

    @abstractmethod
    def close(self) -> None:
        """Release the source; later reads return None."""

    @property
    @abstractmethod
    def ended(self) -> bool:
        """True once the source will deliver no more blocks (end of file, or closed)."""

    def __enter__(self) -> AudioSource:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


class NoAudio(AudioSource):
    """A source that has ended before its first block: for engines that only fill frames (the benchmark, tests)."""

    def read(self, timeout: float | None = None) -> AudioBlock | None:
        """Nothing, ever."""
        return None

    def close(self) -> None:
        """Nothing to release."""
        return None

    @property
    def ended(self) -> bool:
        """Always ended."""
        return True


class MicSource(AudioSource):
    """A microphone through sounddevice.InputStream at the device's own rate, resampled to 16 kHz on read.

    The audio callback only copies into a CaptureRing; `read` resamples. Samples lost to a full ring
    come back as silence (up to one ring's length per gap) so the 16 kHz sample clock keeps pace
    with real time. If the stream stops, errors or goes silent for `stall_seconds`, `on_status` is told
    and the device is reopened every `retry_seconds` until it returns; reads then continue.
    `stream_factory` replaces sounddevice.InputStream (keywords samplerate, blocksize, channels,
    dtype, device, callback); it then requires `samplerate` and skips the device lookup.
    """

    def __init__(
        self,
        device: int | str | None = None,
        block_ms: float = 10.0,
        ring_seconds: float = 2.0,
        stream_factory: Callable[..., Any] | None = None,
        *,
        samplerate: float | None = None,
        retry_seconds: float = 2.0,
        stall_seconds: float = 1.0,
        on_status: Callable[[str], None] | None = None,
    ) -> None:
        if block_ms <= 0 or ring_seconds <= 0 or retry_seconds <= 0 or stall_seconds <= 0:
            raise GesturecastError("block_ms, ring_seconds, retry_seconds and stall_seconds must be positive")
        if stream_factory is not None and samplerate is None:
            raise GesturecastError("MicSource: a stream_factory needs an explicit samplerate")
        self._device_spec = device
        self._block_ms = float(block_ms)
        self._ring_seconds = float(ring_seconds)
        self._custom_factory = stream_factory
        self._requested_rate = samplerate
        self._retry_s = float(retry_seconds)
        self._stall_s = float(stall_seconds)
        self._report = on_status or _log.warning
        self._stream: Any = None
        self._generation = 0
        self._closed = False
        self._wake = threading.Event()
        self._last_callback = 0.0
        self._next_retry = 0.0
        self._outage_start = 0.0
        self._out_pos = 0
        self._last_arrival = -np.inf
        self.restarts = 0
        self.label = "default input" if device is None else repr(device)
        self.input_rate = 0
        self._ring: CaptureRing
        self._resampler: StreamResampler
        try:
            self._open()
        except (OSError, *_portaudio_errors()) as exc:
            raise GesturecastError(f"cannot open microphone {self.label}: {exc}") from None

    @property
    def overflows(self) -> int:
        """Overflow events so far: ring full (consumer too slow) or reported by the device."""
        return self._ring.overflows

    @property
    def dropped_samples(self) -> int:
        """Input-rate samples dropped because the ring was full."""
        return self._ring.dropped_frames

    @property
    def ended(self) -> bool:
        """True after close()."""
        return self._closed

    @property
    def running(self) -> bool:
        """True while a stream is open (False during an outage, between retries)."""
        return self._stream is not None

    def _factory_and_rate(self) -> tuple[Callable[..., Any], Any, float]:
        """The stream constructor, the device argument and the sample rate to open with."""
        if self._custom_factory is not None:
            return self._custom_factory, self._device_spec, float(self._requested_rate)
        sd = devices.load_sounddevice()
        info = devices.resolve_input_device(self._device_spec)
        self.label = f"{info['index']} {info['name']!r}"
        rate = self._requested_rate or info["default_samplerate"]
        return functools.partial(sd.InputStream, latency="low"), info["index"], float(rate)

    def _open(self) -> None:
        """Open and start a stream; (re)build the ring and resampler when the rate changes."""
        factory, device, rate = self._factory_and_rate()
        self._generation += 1
        stream = factory(
            samplerate=rate,
            blocksize=max(1, round(rate * self._block_ms / 1000.0)),
            channels=1,
            dtype="float32",
            device=device,
            callback=self._make_callback(self._generation),
        )
        actual = int(round(float(getattr(stream, "samplerate", rate))))
        if actual != self.input_rate:
            self._new_segment(actual)
        self._last_callback = time.monotonic()
        try:
            stream.start()
        except BaseException:
            _close_quietly(stream)
            raise
        self._stream = stream

    def _new_segment(self, rate: int) -> None:
        """Fresh ring and resampler for a new input rate; output sample positions keep counting."""
        frames = int(np.ceil(rate * self._ring_seconds))
        block = max(1, round(rate * self._block_ms / 1000.0))
        previous = getattr(self, "_ring", None)
        self._ring = CaptureRing(frames, chunks=max(64, 4 * frames // block))
        if previous is not None:
            self._ring.overflows, self._ring.dropped_frames = previous.overflows, previous.dropped_frames
        self._resampler = StreamResampler(rate, MODEL_SR)
        self.input_rate = rate
        self._segment_out0 = self._out_pos
        self._segment_in = 0
        self._anchor: tuple[int, float] | None = None

    def _make_callback(self, generation: int) -> Callable[..., None]:
        """The PortAudio callback for one stream: stamp, copy into the ring, wake the reader. Nothing else."""
        clock = StreamClock()

        def callback(indata: np.ndarray, frames: int, time_info: Any, status: Any) -> None:
            now = time.monotonic()
            if generation != self._generation:
                return
            if getattr(status, "input_overflow", False):
                self._ring.note_overflow()
            capture = clock.capture_time(
                now, float(time_info.inputBufferAdcTime), float(time_info.currentTime), frames, self.input_rate
            )
            self._ring.push(indata, capture)
            self._last_callback = now
            self._wake.set()

        return callback

    def read(self, timeout: float | None = None) -> AudioBlock | None:
        """The next resampled block (waiting up to `timeout` s, forever if None); None on timeout or after close."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._closed:
            self._wake.clear()
            block = self._drain()
            if block is not None:
                return block
            self._supervise()
            wait = _POLL_S if deadline is None else min(_POLL_S, deadline - time.monotonic())
            if wait <= 0:
                return None
            self._wake.wait(wait)
        return None

    def _drain(self) -> AudioBlock | None:
        """Resample everything the callback has captured; None if that yields no 16 kHz sample yet."""
        chunks = self._ring.pop()
        if not chunks:
            return None
        limit = self._ring.capacity
        pieces = []
        for chunk in chunks:
            if chunk.gap:
                pieces.append(np.zeros(min(chunk.gap, limit), dtype=np.float32))
                self._segment_in += len(pieces[-1])
            self._anchor = (self._segment_in, chunk.capture_time)
            pieces.append(chunk.samples)
            self._segment_in += len(chunk.samples)
        out = self._resampler.process(np.concatenate(pieces))
        if len(out) == 0:
            return None
        start = self._out_pos
        self._out_pos += len(out)
        return AudioBlock(out, self._arrival(self._out_pos), start)

    def _arrival(self, end_out: int) -> float:
        """Capture time of the end of 16 kHz sample `end_out` (soxr output is time-aligned with its input)."""
        anchor_in, anchor_time = self._anchor
        in_pos = (end_out - self._segment_out0) * self.input_rate / MODEL_SR
        arrival = anchor_time + (in_pos - anchor_in) / self.input_rate
        self._last_arrival = max(arrival, self._last_arrival)
        return self._last_arrival

    def _supervise(self) -> None:
        """Notice a dead stream and report it; while there is none, try to reopen every retry_seconds."""
        now = time.monotonic()
        if self._stream is not None:
            problem = self._stream_problem(now)
            if problem is not None:
                self._report(f"microphone {self.label} stopped: {problem}; retrying every {self._retry_s:g} s")
                self._drop_stream()
                self._outage_start = now
                self._next_retry = now + self._retry_s
            return
        if now < self._next_retry:
            return
        self._next_retry = now + self._retry_s
        try:
            if self._custom_factory is None:
                devices.rescan()
            self._open()
        except (GesturecastError, OSError, *_portaudio_errors()) as exc:
            _log.info("microphone %s still unavailable: %s", self.label, exc)
            return
        self.restarts += 1
        self._report(f"microphone {self.label} is back after {time.monotonic() - self._outage_start:.1f} s")

    def _stream_problem(self, now: float) -> str | None:
        """Why the open stream is unusable (stopped, PortAudio error, no callbacks), or None if it is fine."""
        try:
            active = bool(self._stream.active)
        except (OSError, *_portaudio_errors()) as exc:
            return f"PortAudio error ({exc})"
        if not active:
            return "the stream stopped (device unplugged or driver error)"
        silent = now - self._last_callback
        if silent > self._stall_s:
            return f"no audio callback for {silent:.1f} s"
        return None

    def _drop_stream(self) -> None:
        """Disown and close the current stream; a late callback from it is ignored by its generation."""
        stream, self._stream = self._stream, None
        self._generation += 1
        _close_quietly(stream)

    def close(self) -> None:
        """Stop and close the stream; idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._stream is not None:
            self._drop_stream()
        self._wake.set()


def _portaudio_errors() -> tuple[type[BaseException], ...]:
    """sounddevice.PortAudioError when sounddevice is already loaded (never imports it)."""
    sd = sys.modules.get("sounddevice")
    error = getattr(sd, "PortAudioError", None)
    return (error,) if isinstance(error, type) else ()


def _close_quietly(stream: Any) -> None:
    """Abort and close a stream, ignoring the errors a vanished device raises."""
    for name in ("abort", "close"):
        try:
            getattr(stream, name)()
        except (OSError, *_portaudio_errors()) as exc:
            _log.debug("closing microphone stream: %s", exc)


class WavSource(AudioSource):
    """A sound file (any rate, loaded as 16 kHz mono) handed out in `block_ms` blocks.

    realtime: each block is released at its absolute deadline start + end_sample / 16 kHz (start =
    the first read), so sleep lateness never accumulates; arrival_time is that deadline. Otherwise
    blocks come immediately, stamped with the read time. loop: the file repeats with start_sample
    still increasing; without it read() returns None at the end.
    """

    def __init__(self, path: str | Path, realtime: bool = True, loop: bool = False, block_ms: float = 10.0) -> None:
        if block_ms <= 0:
            raise GesturecastError(f"block_ms must be positive, got {block_ms}")
        self.path = Path(path)
        self.audio = load_audio(self.path, MODEL_SR)
        self.realtime = realtime
        self.loop = loop
        self.block = max(1, round(MODEL_SR * block_ms / 1000.0))
        self._pos = 0
        self._t0: float | None = None
        self._closed = False

    @property
    def duration(self) -> float:
        """Length of one pass through the file in seconds."""
        return len(self.audio) / MODEL_SR

    @property
    def ended(self) -> bool:
        """True after the last block of a non-looping file, or after close()."""
        return self._closed or (not self.loop and self._pos >= len(self.audio))

    def read(self, timeout: float | None = None) -> AudioBlock | None:
        """The next block (paced in realtime mode); None at the end, after close, or if it is not due within timeout."""
        if self.ended:
            return None
        end = self._pos + self.block if self.loop else min(self._pos + self.block, len(self.audio))
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now
        due = self._t0 + end / MODEL_SR
        if self.realtime and due > now:
            if timeout is not None and due - now > timeout:
                time.sleep(max(0.0, timeout))
                return None
            time.sleep(due - now)
        samples = self.audio[np.arange(self._pos, end) % len(self.audio)]
        block = AudioBlock(samples, due if self.realtime else time.monotonic(), self._pos)
        self._pos = end
        return block

    def close(self) -> None:
        """Stop handing out blocks."""
        self._closed = True
