"""Raw PCM audio from another program, without I/O: the sample formats, decoding bytes to float samples, the JSON
hello of a WebSocket audio client, and the header of a WAV stream (espeak-ng --stdout, sox -t wav -).

Formats are little-endian and interleaved: `s16le` (int16, full scale 32768) and `f32le` (float32, full scale 1.0).
"""

from __future__ import annotations

import json
import struct
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

ENCODINGS = {"s16le": np.dtype("<i2"), "f32le": np.dtype("<f4")}
MIN_RATE, MAX_RATE = 8000, 192000
MAX_CHANNELS = 8
#: Largest float sample accepted (a float stream a little over full scale is audio; beyond this it is not).
MAX_PEAK = 1000.0
MAX_HELLO_BYTES = 4096
#: A WAV data size at or above this (or 0) is a streaming placeholder: read to the end of input instead.
WAV_STREAMING_SIZE = 0x7FFF0000
#: Largest chunk a WAV stream's header may hold before its data (a LIST of tags, say).
MAX_WAV_CHUNK = 1 << 20
_WAVE_FORMAT_PCM, _WAVE_FORMAT_FLOAT, _WAVE_FORMAT_EXTENSIBLE = 1, 3, 0xFFFE


class PcmError(ValueError):
    """PCM input that breaks its declared format; the text says why."""


@dataclass(frozen=True)
class PcmFormat:
    """How a PCM byte stream is laid out: sample encoding, sample rate (Hz) and interleaved channels."""

    encoding: str
    rate: int
    channels: int

    def __post_init__(self) -> None:
        if self.encoding not in ENCODINGS:
            raise PcmError(f"format {self.encoding!r} is not one of {', '.join(ENCODINGS)}")
        if isinstance(self.rate, bool) or not isinstance(self.rate, int) or not MIN_RATE <= self.rate <= MAX_RATE:
            raise PcmError(f"rate must be an integer from {MIN_RATE} to {MAX_RATE} Hz, got {self.rate!r}")
        if (
            isinstance(self.channels, bool)
            or not isinstance(self.channels, int)
            or not 1 <= self.channels <= MAX_CHANNELS
        ):
            raise PcmError(f"channels must be an integer from 1 to {MAX_CHANNELS}, got {self.channels!r}")

    @property
    def frame_bytes(self) -> int:
        """Bytes of one sample frame (one sample per channel)."""
        return ENCODINGS[self.encoding].itemsize * self.channels

    def describe(self) -> str:
        """The format in words, for messages."""
        return f"{self.encoding} {self.rate} Hz {self.channels} channel{'s' if self.channels > 1 else ''}"


def decode_pcm(data: bytes | bytearray | memoryview, fmt: PcmFormat) -> np.ndarray:
    """Whole sample frames of `data` as (frames, channels) float32 in full scale 1.0; PcmError on a partial frame
    or float samples that are not finite or absurdly large."""
    if len(data) % fmt.frame_bytes:
        raise PcmError(f"{len(data)} bytes are not a whole number of {fmt.frame_bytes}-byte {fmt.encoding} frames")
    raw = np.frombuffer(data, dtype=ENCODINGS[fmt.encoding])
    if fmt.encoding == "s16le":
        samples = raw.astype(np.float32) / np.float32(32768.0)
    else:
        samples = raw.astype(np.float32)
        peak = float(np.max(np.abs(samples))) if samples.size else 0.0
        if not np.isfinite(peak):
            raise PcmError("f32le samples include NaN or infinity")
        if peak > MAX_PEAK:
            raise PcmError(f"f32le peak {peak:.3g} is absurd for audio (full scale is 1.0)")
    return samples.reshape(-1, fmt.channels)


def parse_audio_hello(text: str | bytes) -> PcmFormat:
    """{"type": "audio", "format": "s16le" | "f32le", "rate": Hz, "channels": N} -> PcmFormat; PcmError if bad."""
    if not isinstance(text, str):
        raise PcmError('the first message must be the JSON hello {"type": "audio", "format", "rate", "channels"}')
    if len(text.encode("utf-8", "surrogatepass")) > MAX_HELLO_BYTES:
        raise PcmError(f"the hello is over {MAX_HELLO_BYTES} bytes")
    try:
        message = json.loads(text, parse_constant=_refuse_constant)
    except (ValueError, RecursionError):
        raise PcmError("the hello is not valid JSON") from None
    if not isinstance(message, dict) or message.get("type") != "audio":
        raise PcmError('the hello must be a JSON object with "type": "audio"')
    keys = set(message) - {"type"}
    if keys != {"format", "rate", "channels"}:
        raise PcmError("the hello takes exactly format, rate and channels")
    return PcmFormat(message["format"], message["rate"], message["channels"])


def _refuse_constant(name: str) -> float:
    """json.loads hook: NaN and Infinity are not JSON."""
    raise ValueError(f"{name} is not allowed")


def is_wav_start(head: bytes) -> bool:
    """True when the first bytes of a stream are a RIFF/WAVE header's."""
    return head[:4] == b"RIFF"


def parse_wav_header(read: Callable[[int], bytes]) -> tuple[PcmFormat, int | None]:
    """Read a WAV header through `read(n) -> bytes` (exactly n bytes, fewer only at end of input) up to the start of
    its samples; returns the format and the data size in bytes (None: a streaming header, read to the end)."""
    riff = read(12)
    if len(riff) < 12 or riff[:4] != b"RIFF" or riff[8:12] != b"WAVE":
        raise PcmError("starts with RIFF but is not a WAVE stream")
    fmt: PcmFormat | None = None
    while True:
        head = read(8)
        if len(head) < 8:
            raise PcmError("the WAV header ends before its data chunk")
        name, size = head[:4], struct.unpack("<I", head[4:])[0]
        if name == b"data":
            if fmt is None:
                raise PcmError("the WAV stream has no fmt chunk before its data")
            return fmt, None if size == 0 or size >= WAV_STREAMING_SIZE else size
        if size > MAX_WAV_CHUNK:
            raise PcmError(f"the WAV header's {name!r} chunk of {size} bytes is too large")
        body = read(size + (size & 1))
        if len(body) < size:
            raise PcmError("the WAV header ends inside a chunk")
        if name == b"fmt ":
            fmt = _wav_format(body[:size])


def _wav_format(body: bytes) -> PcmFormat:
    """The PcmFormat of a WAV fmt chunk: 16-bit integer or 32-bit float PCM."""
    if len(body) < 16:
        raise PcmError("the WAV fmt chunk is too short")
    code, channels, rate, _, _, bits = struct.unpack("<HHIIHH", body[:16])
    if code == _WAVE_FORMAT_EXTENSIBLE and len(body) >= 26:
        code = struct.unpack("<H", body[24:26])[0]
    if code == _WAVE_FORMAT_PCM and bits == 16:
        encoding = "s16le"
    elif code == _WAVE_FORMAT_FLOAT and bits == 32:
        encoding = "f32le"
    else:
        raise PcmError(f"WAV format {code} with {bits}-bit samples: only 16-bit PCM and 32-bit float are read")
    return PcmFormat(encoding, int(rate), int(channels))
