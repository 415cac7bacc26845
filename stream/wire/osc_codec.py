"""Hand-built OSC 1.0 messages and bundles (big-endian, struct/numpy) and a decoder for tests and monitors.

The encoder is the hot path of the OSC and VMC publishers: a float array becomes its `f` arguments in one
numpy call. Types are explicit: Python/numpy ints become `i` (int32), floats and float arrays `f` (float32),
`str` `s`, bytes `b`; `bool` is refused (python-osc would silently send the `T`/`F` tags instead of `i`).
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

OscArg = int | float | str | bytes | bytearray | np.ndarray | np.generic

IMMEDIATELY = 1  # the OSC time tag meaning "process on arrival"
BUNDLE_HEAD = b"#bundle\x00"
BUNDLE_OVERHEAD = len(BUNDLE_HEAD) + 8  # "#bundle" string + 64-bit time tag
ELEMENT_OVERHEAD = 4  # the int32 size before each bundle element

_INT32 = struct.Struct(">i")
_FLOAT32 = struct.Struct(">f")
_UINT64 = struct.Struct(">Q")


class OscDecodeError(ValueError):
    """Bytes that are not a well-formed OSC packet."""


@dataclass(frozen=True)
class OscMessage:
    """A decoded message: address, type tags (without the leading comma) and Python values."""

    address: str
    typetags: str
    args: tuple[object, ...]


@dataclass(frozen=True)
class OscBundle:
    """A decoded bundle: its 64-bit time tag and elements (messages or nested bundles)."""

    timetag: int
    elements: tuple[OscMessage | OscBundle, ...]


def padded_size(size: int) -> int:
    """Round `size` up to the next multiple of 4 (OSC aligns everything to 32 bits)."""
    return (size + 3) & ~3


@lru_cache(maxsize=1024)
def osc_string(text: str) -> bytes:
    """Encode `text` as an OSC string: UTF-8, at least one NUL, padded with NULs to a multiple of 4."""
    raw = text.encode("utf-8")
    if b"\x00" in raw:
        raise ValueError(f"OSC strings cannot contain NUL: {text!r}")
    return raw + b"\x00" * (padded_size(len(raw) + 1) - len(raw))


def osc_blob(data: bytes | bytearray | memoryview) -> bytes:
    """Encode bytes as an OSC blob: int32 size, the bytes, NUL padding to a multiple of 4."""
    raw = bytes(data)
    return _INT32.pack(len(raw)) + raw + b"\x00" * (padded_size(len(raw)) - len(raw))


def _encode_arg(arg: OscArg) -> tuple[str, bytes]:
    """Return (type tags, payload) for one argument; arrays give one `f` per element."""
    if isinstance(arg, (bool, np.bool_)):
        raise TypeError("a bool is not sent as an OSC argument: pass int(value) for `i`")
    if isinstance(arg, (int, np.integer)):
        return "i", _INT32.pack(int(arg))
    if isinstance(arg, (float, np.floating)):
        return "f", _FLOAT32.pack(float(arg))
    if isinstance(arg, str):
        return "s", osc_string(arg)
    if isinstance(arg, (bytes, bytearray, memoryview)):
        return "b", osc_blob(arg)
    if isinstance(arg, np.ndarray):
        if arg.dtype.kind not in "fiu":
            raise TypeError(f"only numeric arrays are sent as OSC floats, got dtype {arg.dtype}")
        return "f" * arg.size, np.asarray(arg, dtype=">f4").tobytes()
    raise TypeError(f"cannot encode {type(arg).__name__} as an OSC argument")


def encode_message(address: str, *args: OscArg) -> bytes:
    """Encode one OSC message; numpy arrays expand to float32 `f` arguments (flattened, C order)."""
    if not address.startswith("/"):
        raise ValueError(f"OSC addresses start with '/': {address!r}")
    tags = [","]
    payloads = []
    for arg in args:
        tag, payload = _encode_arg(arg)
        tags.append(tag)
        payloads.append(payload)
    return b"".join((osc_string(address), osc_string("".join(tags)), *payloads))


@lru_cache(maxsize=256)
def _fixed_message_parts(address: str, prefix: str, count: int) -> tuple[bytes, struct.Struct]:
    """The address and type tags of a message of `prefix` (i/f tags) then `count` floats, and the prefix's packer."""
    if set(prefix) - {"i", "f"}:
        raise ValueError(f"a fixed message prefix has only i and f arguments, got {prefix!r}")
    return osc_string(address) + osc_string("," + prefix + "f" * count), struct.Struct(">" + prefix)


def encode_fixed_message(address: str, prefix: str, numbers: tuple[int | float, ...], *arrays: np.ndarray) -> bytes:
    """`encode_message(address, *numbers, *arrays)` byte for byte, for `numbers` typed by `prefix` (i/f tags) and
    float arrays, with the head encoded once per address and size: the frame loop sends several such messages
    per avatar per frame."""
    flat = [np.asarray(a, dtype=">f4").reshape(-1) for a in arrays]
    head, packer = _fixed_message_parts(address, prefix, sum(f.shape[0] for f in flat))
    return b"".join((head, packer.pack(*numbers), *(f.tobytes() for f in flat)))


def encode_bundle(elements: Iterable[bytes], timetag: int = IMMEDIATELY) -> bytes:
    """Encode a bundle of already-encoded messages (or bundles), each prefixed with its int32 size."""
    parts = [BUNDLE_HEAD, _UINT64.pack(timetag)]
    for element in elements:
        parts.append(_INT32.pack(len(element)))
        parts.append(element)
    return b"".join(parts)


def message_size(address: str, typetags: str) -> int:
    """Size in bytes of a message whose arguments are all 4-byte (`i`/`f`) types; `typetags` has no comma."""
    if set(typetags) - {"i", "f"}:
        raise ValueError(f"message_size counts only i and f arguments, got {typetags!r}")
    return len(osc_string(address)) + padded_size(len(typetags) + 2) + 4 * len(typetags)


def decode_packet(data: bytes) -> OscMessage | OscBundle:
    """Decode one datagram: a message or a (possibly nested) bundle; raises OscDecodeError when malformed."""
    view = memoryview(data)
    if bytes(view[:8]) == BUNDLE_HEAD:
        return _decode_bundle(view)
    return _decode_message(view)


def iter_messages(packet: OscMessage | OscBundle) -> Iterator[OscMessage]:
    """Yield the messages of a packet in order, flattening nested bundles."""
    if isinstance(packet, OscMessage):
        yield packet
        return
    for element in packet.elements:
        yield from iter_messages(element)


def _decode_bundle(view: memoryview) -> OscBundle:
    """Decode a bundle whose `#bundle` head has already been recognised."""
    if len(view) < BUNDLE_OVERHEAD:
        raise OscDecodeError("bundle shorter than its header")
    (timetag,) = _UINT64.unpack_from(view, 8)
    elements = []
    offset = BUNDLE_OVERHEAD
    while offset < len(view):
        if offset + 4 > len(view):
            raise OscDecodeError("bundle element size cut off")
        (size,) = _INT32.unpack_from(view, offset)
        start, offset = offset + 4, offset + 4 + size
        if size <= 0 or size % 4 or offset > len(view):
            raise OscDecodeError(f"bundle element of bad size {size}")
        elements.append(decode_packet(bytes(view[start:offset])))
    return OscBundle(timetag, tuple(elements))


def _read_string(view: memoryview, offset: int) -> tuple[str, int]:
    """Read an OSC string at `offset`; return it and the offset after its padding."""
    end = bytes(view[offset:]).find(b"\x00")
    if end < 0:
        raise OscDecodeError("string without NUL terminator")
    stop = offset + padded_size(end + 1)
    if stop > len(view) or any(view[offset + end : stop]):
        raise OscDecodeError("string padding missing or not NUL")
    return bytes(view[offset : offset + end]).decode("utf-8"), stop


def _decode_message(view: memoryview) -> OscMessage:
    """Decode a single message, reading runs of `f` arguments with one numpy call."""
    address, offset = _read_string(view, 0)
    if not address.startswith("/"):
        raise OscDecodeError(f"address does not start with '/': {address!r}")
    if offset == len(view):
        return OscMessage(address, "", ())
    tags, offset = _read_string(view, offset)
    if not tags.startswith(","):
        raise OscDecodeError(f"type tag string does not start with ',': {tags!r}")
    tags = tags[1:]
    args: list[object] = []
    position = 0
    while position < len(tags):
        tag = tags[position]
        if tag == "f":
            run = len(tags[position:]) - len(tags[position:].lstrip("f"))
            args.extend(_read_fixed(view, offset, ">f4", run).tolist())
            offset += 4 * run
            position += run
            continue
        value, offset = _read_arg(view, offset, tag)
        args.append(value)
        position += 1
    if offset != len(view):
        raise OscDecodeError(f"{len(view) - offset} bytes after the last argument")
    return OscMessage(address, tags, tuple(args))


def _read_fixed(view: memoryview, offset: int, dtype: str, count: int) -> np.ndarray:
    """Read `count` fixed-size values of `dtype` at `offset`, checking they fit."""
    size = np.dtype(dtype).itemsize * count
    if offset + size > len(view):
        raise OscDecodeError("arguments cut off")
    return np.frombuffer(view, dtype=dtype, count=count, offset=offset)


_FIXED_TAGS = {"i": ">i4", "d": ">f8", "h": ">i8", "t": ">u8"}
_NO_DATA_TAGS = {"T": True, "F": False, "N": None, "I": float("inf")}


def _read_arg(view: memoryview, offset: int, tag: str) -> tuple[object, int]:
    """Read one non-`f` argument; return its value and the offset after it."""
    if tag in _FIXED_TAGS:
        dtype = _FIXED_TAGS[tag]
        return _read_fixed(view, offset, dtype, 1)[0].item(), offset + np.dtype(dtype).itemsize
    if tag in _NO_DATA_TAGS:
        return _NO_DATA_TAGS[tag], offset
    if tag == "s":
        return _read_string(view, offset)
    if tag == "b":
        (size,) = _read_fixed(view, offset, ">i4", 1).tolist()
        stop = offset + 4 + padded_size(size)
        if size < 0 or stop > len(view):
            raise OscDecodeError("blob cut off")
        return bytes(view[offset + 4 : offset + 4 + size]), stop
    raise OscDecodeError(f"unsupported type tag {tag!r}")
