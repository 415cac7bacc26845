"""Audio from another program (a virtual agent's TTS): PCM on standard input or on the WebSocket server's /audio
path, handed out as 16 kHz AudioBlocks like a microphone's.

A producer (the stdin reader thread, the WebSocket server's loop) decodes and resamples (soxr's streaming resampler,
as for a microphone) into a PcmFeed; the frame loop's reads only copy out of it, so no producer ever blocks the loop.
The feed is a preallocated ring of BUFFER_SECONDS of 16 kHz audio. A full feed holds its producer back instead of
dropping audio: the stdin reader stops reading, so the pipe blocks its writer; the WebSocket handler stops reading,
so TCP holds back the client's sends.

Real time (the default): blocks are released on a steady 16 kHz clock, each at its deadline and stamped with it, as
a WAV replay is. Audio that comes after a gap (the producer quiet, absent or late) starts playing `jitter_s` after it
arrived, and the gap is filled with silence meanwhile, so the avatar idles as in silence and resumes when audio comes
back. Fast (`realtime=False`): blocks are handed out as soon as audio is in the feed, stamped with the time it came,
and no silence is ever inserted, so the poses are those of offline generation on the same audio.
"""

from __future__ import annotations

import logging
import math
import sys
import threading
import time
from typing import TYPE_CHECKING, BinaryIO

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.audio_io import MODEL_SR, StreamResampler
from gesturecast.stream.live.sources import AudioBlock, AudioSource
from gesturecast.stream.wire.pcm_format import PcmError, PcmFormat, decode_pcm, is_wav_start, parse_wav_header

if TYPE_CHECKING:
    from gesturecast.stream.live.session import SessionOptions

_log = logging.getLogger(__name__)

#: 16 kHz audio the feed holds: how far a producer may run ahead of real time before it is held back.
BUFFER_SECONDS = 30.0
#: Default playout delay after a gap: audio that comes up to this late still plays without a gap of silence.
JITTER_S = 0.04
#: Arrival stamps the feed keeps (one per write; when full, the newest absorbs the next write).
_SLOTS = 1024
#: Room kept beyond a chunk's resampled length: soxr's output per chunk varies, and a stream's end flushes its tail.
RESAMPLER_SLACK = 2048
#: The most samples one fast read hands out (100 ms).
FAST_BLOCK = 1600
#: The most bytes the stdin reader takes per read.
STDIN_CHUNK = 8192
#: How often a producer held back by a full feed looks again (s).
ROOM_POLL_S = 0.1


class PcmFeed:
    """Bounded, thread-safe ring of 16 kHz mono float32 from one producer at a time to one reader.

    A producer calls `begin(rate)`, then `write` chunks of (frames, channels) float32 while `room_for` them, then
    `end()`; `finish()` means no audio will ever come again (end of input, or the source closed). `finish_on_end`:
    the first producer's `end` finishes the feed (one client in fast mode). Audio written without room is dropped
    and counted in `dropped` (a producer that checks `room_for` first never loses any).
    """

    def __init__(self, seconds: float = BUFFER_SECONDS, *, finish_on_end: bool = False) -> None:
        self._data = np.zeros(max(1, int(seconds * MODEL_SR)), dtype=np.float32)
        self._ends = np.zeros(_SLOTS, dtype=np.int64)
        self._times = np.zeros(_SLOTS, dtype=np.float64)
        self._slots_written = self._slots_read = 0
        self._written = self._read = 0
        self._cond = threading.Condition()
        self._resampler: StreamResampler | None = None
        self.finish_on_end = finish_on_end
        self.finished = False
        self.error: str | None = None
        self.dropped = 0
        self.streams = 0

    @property
    def capacity(self) -> int:
        """16 kHz samples the feed holds."""
        return self._data.shape[0]

    @property
    def seconds(self) -> float:
        """The feed's length in seconds."""
        return self.capacity / MODEL_SR

    def begin(self, rate: int) -> None:
        """A producer's stream starts at `rate` Hz: a fresh resampler (the previous stream, if any, is ended)."""
        if self._resampler is not None:
            self.end()
        self._resampler = StreamResampler(rate, MODEL_SR)
        self.streams += 1

    def room_for(self, frames: int, rate: int) -> bool:
        """Whether `frames` input frames at `rate` Hz fit now (with slack for the resampler)."""
        needed = math.ceil(frames * MODEL_SR / rate) + RESAMPLER_SLACK
        with self._cond:
            return self.capacity - (self._written - self._read) >= needed

    def wait_for_room(self, frames: int, rate: int, timeout: float) -> bool:
        """Block a producer thread until `room_for(frames, rate)` or the feed finishes, at most `timeout` s."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while not self.finished:
                if (
                    self.capacity - (self._written - self._read)
                    >= math.ceil(frames * MODEL_SR / rate) + RESAMPLER_SLACK
                ):
                    return True
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._cond.wait(remaining)
        return False

    def write(self, pcm: np.ndarray) -> None:
        """Resample one chunk of the current stream (frames, channels) into the feed, stamped with the time now."""
        if self._resampler is None:
            raise GesturecastError("PcmFeed.write before begin")
        self._put(self._resampler.process(pcm), time.monotonic())

    def end(self) -> None:
        """The current stream ends: its resampler's tail goes in; with `finish_on_end` the feed finishes."""
        if self._resampler is not None:
            self._put(self._resampler.flush(), time.monotonic())
            self._resampler = None
        if self.finish_on_end:
            self.finish()

    def finish(self, error: str | None = None) -> None:
        """No more audio will come (`error`: why the input failed, raised by the source's next read)."""
        with self._cond:
            self.finished = True
            if error is not None and self.error is None:
                self.error = error
            self._cond.notify_all()

    def _put(self, samples: np.ndarray, now: float) -> None:
        """Copy 16 kHz samples in after what is there (only the producer writes past `_written`)."""
        with self._cond:
            start, free = self._written, self.capacity - (self._written - self._read)
        count = min(len(samples), free)
        self.dropped += len(samples) - count
        if count == 0:
            return
        offset = start % self.capacity
        head = min(count, self.capacity - offset)
        self._data[offset : offset + head] = samples[:head]
        self._data[: count - head] = samples[head:count]
        with self._cond:
            self._written += count
            if self._slots_written - self._slots_read == _SLOTS:
                last = (self._slots_written - 1) % _SLOTS
            else:
                last = self._slots_written % _SLOTS
                self._slots_written += 1
            self._ends[last], self._times[last] = self._written, now
            self._cond.notify_all()

    def available(self) -> int:
        """16 kHz samples waiting to be read."""
        with self._cond:
            return self._written - self._read

    @property
    def drained(self) -> bool:
        """True once the feed has finished and everything in it was read."""
        with self._cond:
            return self.finished and self._written == self._read

    def next_arrival(self) -> float | None:
        """When the audio holding the next unread sample came (time.monotonic()), or None when the feed is empty."""
        with self._cond:
            if self._written == self._read:
                return None
            return float(self._times[self._slots_read % _SLOTS])

    def wait_for_data(self, timeout: float | None) -> bool:
        """Block the reader until audio is waiting or the feed finishes, at most `timeout` s (None: no limit)."""
        with self._cond:
            return self._cond.wait_for(lambda: self._written > self._read or self.finished, timeout)

    def take(self, count: int) -> tuple[np.ndarray, float]:
        """Up to `count` samples, oldest first, and when the audio holding the last of them came (NaN if none)."""
        with self._cond:
            start, available = self._read, self._written - self._read
        count = min(count, available)
        offset = start % self.capacity
        head = min(count, self.capacity - offset)
        out = np.concatenate([self._data[offset : offset + head], self._data[: count - head]])
        with self._cond:
            arrival = float("nan")
            end = start + count
            slot = self._slots_read
            while slot < self._slots_written and count:
                if self._ends[slot % _SLOTS] >= end:
                    arrival = float(self._times[slot % _SLOTS])
                    break
                slot += 1
            self._read = end
            while self._slots_read < self._slots_written and self._ends[self._slots_read % _SLOTS] <= end:
                self._slots_read += 1
            self._cond.notify_all()
        return out, arrival


class PcmSource(AudioSource):
    """16 kHz AudioBlocks out of a PcmFeed, in real time or as fast as audio comes (see the module docstring).

    `start_on_data`: the real-time clock starts when the first audio comes (stdin: no frames before it); otherwise
    at the first read, with silence until audio comes (the WebSocket input: the avatar idles from the start).
    """

    def __init__(
        self,
        feed: PcmFeed,
        *,
        realtime: bool = True,
        start_on_data: bool = True,
        jitter_s: float = JITTER_S,
        block_ms: float = 10.0,
    ) -> None:
        if block_ms <= 0 or not 0.0 <= jitter_s <= 1.0:
            raise GesturecastError(f"block_ms must be positive and the jitter 0..1000 ms, got {block_ms}, {jitter_s}")
        self.feed = feed
        self.realtime = realtime
        self.block = max(1, round(MODEL_SR * block_ms / 1000.0))
        self._start_on_data = start_on_data
        self._jitter = float(jitter_s)
        self._t0: float | None = None
        self._pos = 0
        self._waiting = True  # no audio is playing: silence until the feed's next audio is due
        self._closed = False
        self.underruns = 0  # times the audio ran out before its producer said it ended
        self.silence_samples = 0  # 16 kHz samples of silence filled in (real time only)

    @property
    def ended(self) -> bool:
        """True after close(), or once the input has ended and all of it was handed out."""
        return self._closed or self.feed.drained

    def read(self, timeout: float | None = None) -> AudioBlock | None:
        """The next block (waiting up to `timeout` s); None on timeout or at the end; GesturecastError when the
        input broke its format."""
        if self.feed.error is not None:
            raise GesturecastError(self.feed.error)
        if self.ended:
            return None
        return self._read_paced(timeout) if self.realtime else self._read_fast(timeout)

    def _read_fast(self, timeout: float | None) -> AudioBlock | None:
        """Whatever audio is waiting (up to FAST_BLOCK samples), stamped with the time it came."""
        if self.feed.available() == 0 and not self.feed.wait_for_data(timeout):
            return None
        samples, arrival = self.feed.take(FAST_BLOCK)
        if len(samples) == 0:
            return None
        block = AudioBlock(samples, arrival, self._pos)
        self._pos += len(samples)
        return block

    def _read_paced(self, timeout: float | None) -> AudioBlock | None:
        """The next block at its deadline on the 16 kHz clock: audio when it is due, else silence."""
        if self._t0 is None:
            arrival = self.feed.next_arrival() if self._start_on_data else time.monotonic()
            if arrival is None:
                self.feed.wait_for_data(timeout)
                return None
            self._t0 = arrival + (self._jitter if self._start_on_data else 0.0)
            self._waiting = not self._start_on_data
        due = self._t0 + (self._pos + self.block) / MODEL_SR
        wait = due - time.monotonic()
        if wait > 0:
            if timeout is not None and wait > timeout:
                time.sleep(max(0.0, timeout))
                return None
            time.sleep(wait)
        samples = self._next_block(due - self.block / MODEL_SR)
        if samples is None:
            return None
        block = AudioBlock(samples, due, self._pos)
        self._pos += len(samples)
        return block

    def _next_block(self, start_time: float) -> np.ndarray | None:
        """One block starting at `start_time`: the feed's audio once it is due (its arrival + jitter), padded with
        silence when it runs out; the input's last samples unpadded; None when nothing is left."""
        feed = self.feed
        if self._waiting:
            arrival = feed.next_arrival()
            if arrival is not None and (start_time >= arrival + self._jitter or feed.finished):
                self._waiting = False
        if self._waiting:
            self.silence_samples += self.block
            return np.zeros(self.block, dtype=np.float32)
        samples, _ = feed.take(self.block)
        if len(samples) == self.block:
            return samples
        if feed.drained:
            return samples if len(samples) else None
        self._waiting = True
        self.underruns += 1
        self.silence_samples += self.block - len(samples)
        return np.concatenate([samples, np.zeros(self.block - len(samples), dtype=np.float32)])

    def close(self) -> None:
        """Stop handing out blocks and tell producers no more audio is wanted."""
        self._closed = True
        self.feed.finish()


class StdinSource(PcmSource):
    """Raw PCM, or a WAV stream (sniffed by its "RIFF" start), from standard input or any binary stream.

    Raw PCM needs its rate; its encoding defaults to s16le and channels to 1. A WAV stream carries all three: a
    flag given beside one must agree with its header. Opening waits for the input's first bytes; a reader thread
    then fills the feed, holding back (so the pipe blocks its writer) while the feed is full. End of input ends
    the stream once everything was handed out; input that breaks its format raises from the next read.
    """

    def __init__(
        self,
        stream: BinaryIO | None = None,
        *,
        encoding: str | None = None,
        rate: int | None = None,
        channels: int | None = None,
        realtime: bool = True,
        jitter_s: float = JITTER_S,
        buffer_seconds: float = BUFFER_SECONDS,
    ) -> None:
        self._stream = stream if stream is not None else sys.stdin.buffer
        self._pending = b""
        head = self._read_exact(4)
        if not head:
            raise GesturecastError("--stdin: standard input ended before any audio")
        try:
            if is_wav_start(head):
                self._pending = head
                self.format, self._limit = parse_wav_header(self._read_exact)
                _check_header_flags(self.format, encoding, rate, channels)
            else:
                if rate is None:
                    raise GesturecastError(
                        "--stdin: raw PCM needs --rate HZ (a WAV stream on stdin carries its own rate)"
                    )
                self.format, self._limit = PcmFormat(encoding or "s16le", rate, channels or 1), None
                self._pending = head
        except PcmError as exc:
            raise GesturecastError(f"--stdin: {exc}") from None
        super().__init__(PcmFeed(buffer_seconds), realtime=realtime, start_on_data=True, jitter_s=jitter_s)
        self.feed.begin(self.format.rate)
        self._thread = threading.Thread(target=self._pump, name="gesturecast-stdin", daemon=True)
        self._thread.start()

    def _read_exact(self, count: int) -> bytes:
        """`count` bytes (fewer only at end of input), the ones put back first."""
        data, self._pending = self._pending[:count], self._pending[count:]
        while len(data) < count:
            more = self._stream.read(count - len(data))
            if not more:
                break
            data += more
        return data

    def _read_some(self, limit: int) -> bytes:
        """What the input has now, at most `limit` bytes (blocks only until some come); b"" at end of input."""
        if self._pending:
            data, self._pending = self._pending[:limit], self._pending[limit:]
            return data
        return getattr(self._stream, "read1", self._stream.read)(limit)

    def _pump(self) -> None:
        """The reader thread: bytes -> whole frames -> the feed, until end of input, a format error, or close."""
        fmt, carry, total = self.format, b"", 0
        try:
            while not self.feed.finished:
                want = STDIN_CHUNK if self._limit is None else min(STDIN_CHUNK, self._limit - total)
                data = self._read_some(want) if want > 0 else b""
                if not data:
                    break
                total += len(data)
                data = carry + data
                whole = len(data) - len(data) % fmt.frame_bytes
                carry = data[whole:]
                if whole:
                    pcm = decode_pcm(data[:whole], fmt)
                    while not self.feed.wait_for_room(len(pcm), fmt.rate, ROOM_POLL_S):
                        if self.feed.finished:
                            return
                    self.feed.write(pcm)
        except PcmError as exc:
            self.feed.finish(f"--stdin: {exc} (after {total} bytes)")
            return
        except (OSError, ValueError) as exc:  # ValueError: the stream was closed under the reader
            self.feed.finish(f"--stdin: cannot read standard input: {exc}")
            return
        if carry:
            _log.warning("--stdin: the input ended inside a sample frame; its last %d bytes were dropped", len(carry))
        self.feed.end()
        self.feed.finish()


def _check_header_flags(fmt: PcmFormat, encoding: str | None, rate: int | None, channels: int | None) -> None:
    """Refuse --format, --rate or --channels given beside a WAV header that says otherwise."""
    flags = (("--format", encoding, fmt.encoding), ("--rate", rate, fmt.rate), ("--channels", channels, fmt.channels))
    for flag, given, actual in flags:
        if given is not None and given != actual:
            raise GesturecastError(f"--stdin: the WAV header says {fmt.describe()}, but {flag} is {given}")


def ws_audio_source(*, realtime: bool = True, jitter_s: float = JITTER_S) -> PcmSource:
    """The source behind the WebSocket server's audio input (give its `feed` to the server): in real time it runs
    from the start, silent until a client sends audio; fast, the first client's audio is the whole stream."""
    return PcmSource(PcmFeed(finish_on_end=not realtime), realtime=realtime, start_on_data=False, jitter_s=jitter_s)


def open_pcm_source(options: SessionOptions) -> PcmSource:
    """The --stdin or --ws-audio source a session's options ask for (real time unless --fast)."""
    jitter = JITTER_S if options.jitter_ms is None else options.jitter_ms / 1000.0
    if not 0.0 <= jitter <= 1.0:
        raise GesturecastError(f"--jitter-ms must be from 0 to 1000, got {options.jitter_ms:g}")
    if options.ws_audio:
        if (options.pcm_format, options.pcm_rate, options.pcm_channels) != (None, None, None):
            raise GesturecastError("--format, --rate and --channels are for --stdin: an audio client's hello says them")
        return ws_audio_source(realtime=not options.fast, jitter_s=jitter)
    return StdinSource(
        encoding=options.pcm_format,
        rate=options.pcm_rate,
        channels=options.pcm_channels,
        realtime=not options.fast,
        jitter_s=jitter,
    )
