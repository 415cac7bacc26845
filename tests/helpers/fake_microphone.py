"""A stand-in microphone: runs MicSource's real callback from a thread, as sounddevice.InputStream would.

These machines have no sound card, so the microphone path is driven by `FakeInputStream`, with
PortAudio-like time_info and CallbackFlags-like status objects.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gesturecast.model.features.audio_io import load_audio
from gesturecast.stream.live.sources import AudioBlock, MicSource

SR = 16000
#: Stream-clock origin of the stand-in: PortAudio's clock has an unspecified origin.
CLOCK_OFFSET = 5000.0
#: Stand-in input latency: the callback runs this long after the block's last sample was captured.
LATENCY = 0.002


@dataclass
class TimeInfo:
    """Like PortAudio's PaStreamCallbackTimeInfo (stream-clock seconds)."""

    inputBufferAdcTime: float
    currentTime: float
    outputBufferDacTime: float = 0.0


@dataclass
class Flags:
    """Like sounddevice.CallbackFlags, reduced to the flag MicSource reads."""

    input_overflow: bool = False


@dataclass
class FakeDevice:
    """The stand-in microphone shared by every stream opened on it: signal, pacing and scripted faults.

    speed: audio seconds per wall second (np.inf: as fast as possible). zero_adc: report
    inputBufferAdcTime = 0 like some host APIs. fault_at: sample position where the stream dies by
    `fault` ("inactive": active goes False, "error": active raises, "hang": callbacks just stop);
    the device is then unavailable (opening raises OSError) for `outage` seconds. gate_at: position
    where feeding waits for `gate`. overflow_blocks: block numbers flagged input_overflow.
    """

    signal: np.ndarray
    rate: int
    block: int = 480
    speed: float = 1.0
    zero_adc: bool = False
    fault_at: int | None = None
    fault: str = "inactive"
    outage: float = 0.3
    gate_at: int | None = None
    overflow_blocks: frozenset[int] = frozenset()
    pos: int = 0
    blocks_sent: int = 0
    t_capture0: float | None = None
    opened: int = 0
    failed_opens: int = 0
    available: bool = True
    gate: threading.Event = field(default_factory=threading.Event)
    reached_gate: threading.Event = field(default_factory=threading.Event)
    finished: threading.Event = field(default_factory=threading.Event)

    def factory(
        self, *, samplerate: float, blocksize: int, channels: int, dtype: str, device: object, callback: object
    ) -> FakeInputStream:
        """Stands in for sounddevice.InputStream(...), with the same keywords."""
        assert samplerate == self.rate and channels == 1 and dtype == "float32" and blocksize > 0
        if not self.available:
            self.failed_opens += 1
            raise OSError("device unplugged")
        self.opened += 1
        return FakeInputStream(self, callback)

    def come_back_later(self) -> None:
        """Make the device unavailable for `outage` seconds, then available again."""
        self.available = False
        threading.Timer(self.outage, lambda: setattr(self, "available", True)).start()


class FakeInputStream:
    """Runs the real callback from a thread, pacing blocks to absolute deadlines of the capture clock."""

    def __init__(self, device: FakeDevice, callback: object) -> None:
        self.device, self.callback = device, callback
        self.samplerate = float(device.rate)
        self._active, self._raise = False, False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @property
    def active(self) -> bool:
        if self._raise:
            raise OSError("Unanticipated host error")
        return self._active

    def start(self) -> None:
        self._active = True
        self._thread.start()

    def abort(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(2.0)
        self._active = False

    def close(self) -> None:
        self.abort()

    def _run(self) -> None:
        dev = self.device
        wall0 = time.monotonic()
        if dev.t_capture0 is None:
            dev.t_capture0 = wall0
        pos0 = dev.pos
        while not self._stop.is_set() and dev.pos < len(dev.signal):
            if dev.gate_at is not None and dev.pos >= dev.gate_at and not dev.gate.is_set():
                dev.reached_gate.set()
                dev.gate.wait()
            end = min(dev.pos + dev.block, len(dev.signal))
            if np.isfinite(dev.speed):
                captured = wall0 + (dev.pos - pos0) / dev.rate / dev.speed  # this block's first sample came in
                delay = captured + (end - dev.pos) / dev.rate / dev.speed + LATENCY - time.monotonic()
                if delay > 0:
                    self._stop.wait(delay)
            now = time.monotonic()
            if not np.isfinite(dev.speed):
                captured = now - LATENCY - (end - dev.pos) / dev.rate
            adc = 0.0 if dev.zero_adc else captured + CLOCK_OFFSET
            chunk = dev.signal[dev.pos : end, None]
            self.callback(
                chunk, len(chunk), TimeInfo(adc, now + CLOCK_OFFSET), Flags(dev.blocks_sent in dev.overflow_blocks)
            )
            dev.pos, dev.blocks_sent = end, dev.blocks_sent + 1
            if dev.fault_at is not None and dev.pos >= dev.fault_at:
                dev.fault_at = None
                dev.come_back_later()
                if dev.fault == "inactive":
                    self._active = False
                elif dev.fault == "error":
                    self._raise = True
                return
        dev.finished.set()


def speech_clip(data_dir: Path, seconds: float, pad: float = 0.1) -> np.ndarray:
    """A stretch of real speech at 16 kHz (from 0.3 s into an ARCTIC clip) with `pad` s of silence after it."""
    audio = load_audio(data_dir / "speech" / "arctic_a0007.wav")
    clip = audio[int(0.3 * SR) : int((0.3 + seconds) * SR)]
    return np.concatenate([clip, np.zeros(int(pad * SR), np.float32)])


def read_until(source: MicSource, n_samples: int, limit_s: float = 10.0) -> list[tuple[AudioBlock, float]]:
    """Read blocks (with the time each read returned) until `n_samples` 16 kHz samples arrived."""
    got, total, stop = [], 0, time.monotonic() + limit_s
    while total < n_samples and time.monotonic() < stop:
        block = source.read(timeout=0.2)
        if block is not None:
            got.append((block, time.monotonic()))
            total += len(block.samples)
    return got
