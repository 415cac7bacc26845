"""BVH motion files: a tolerant reader with one precise error per bad file, and an atomic writer.

Conventions: a joint's position channels replace its OFFSET as its local translation (joints without
them use the OFFSET); rotation channels multiply left to right in the order listed (R = R1 R2 R3);
angles are degrees; `Frame Time` gives fps (snapped to an integer when within 1e-4 relative).

Limits that keep a hostile file from exhausting the stack or memory, each refused with one line: only
regular files are opened (a FIFO or device is never read), at most MAX_JOINTS joints nested at most
MAX_DEPTH deep, a frame rate of MIN_FPS..MAX_FPS, and a `Frames:` count the file's size could hold.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gesturecast.model.core.atomic import atomic_write
from gesturecast.model.core.errors import InputFileError
from gesturecast.model.core.input_files import read_regular_bytes
from gesturecast.model.geometry.rotations import euler_to_quat, quat_identity, quat_to_euler
from gesturecast.model.geometry.skeleton import POSITION_CHANNELS, Motion, Skeleton

_ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
_CANONICAL = {c.lower(): c for c in POSITION_CHANNELS + _ROTATION_CHANNELS}
MAX_JOINTS = 1024
MAX_DEPTH = 128
MIN_FPS, MAX_FPS = 1.0, 1000.0
#: Rows formatted by one %-formatting call in `format_rows` (bounds the argument tuple of a long take).
FORMAT_BLOCK = 256


@dataclass
class _Token:
    text: str
    line: int


@dataclass
class _Hierarchy:
    names: list[str] = field(default_factory=list)
    parents: list[int] = field(default_factory=list)
    offsets: list[tuple[float, float, float]] = field(default_factory=list)
    channels: list[tuple[str, ...]] = field(default_factory=list)
    end_sites: list[tuple[int, tuple[float, float, float]]] = field(default_factory=list)


class _Tokens:
    """Whitespace tokens of the header with their line numbers; braces are tokens of their own."""

    def __init__(self, path: Path, lines: list[str]) -> None:
        self.path = path
        self.items = [
            _Token(text, number)
            for number, line in enumerate(lines, start=1)
            for text in line.replace("{", " { ").replace("}", " } ").split()
        ]
        self.pos = 0
        self.last_line = len(lines)

    def peek(self) -> _Token | None:
        return self.items[self.pos] if self.pos < len(self.items) else None

    def next(self, what: str) -> _Token:
        token = self.peek()
        if token is None:
            raise InputFileError(self.path, f"file ends while expecting {what} (truncated?)", line=self.last_line)
        self.pos += 1
        return token

    def expect(self, text: str) -> _Token:
        token = self.next(f"'{text}'")
        if token.text.upper() != text.upper():
            raise InputFileError(self.path, f"expected '{text}', found '{token.text}'", line=token.line)
        return token

    def number(self, what: str) -> float:
        token = self.next(what)
        try:
            value = float(token.text)
        except ValueError:
            raise InputFileError(self.path, f"{what}: '{token.text}' is not a number", line=token.line) from None
        if not math.isfinite(value):
            raise InputFileError(self.path, f"{what} is {token.text}", line=token.line)
        return value

    def rest_of_line(self, line: int) -> str:
        """The tokens remaining on `line` (a joint name may contain spaces), stopping at a brace."""
        parts = []
        while (token := self.peek()) is not None and token.line == line and token.text not in ("{", "}"):
            parts.append(token.text)
            self.pos += 1
        return " ".join(parts)


def _is_count(text: str) -> bool:
    """Whether `text` is a plain whole number of at most 18 ASCII digits (int() of it is cheap and exact)."""
    return text.isascii() and text.isdigit() and len(text) <= 18


def _read_lines(path: Path) -> list[str]:
    """The file's text lines (any newline convention); binary files and anything but a regular file
    (a FIFO would block forever, a device never end) are rejected before opening."""
    raw = read_regular_bytes(path)
    if b"\x00" in raw[:4096]:
        raise InputFileError(path, "not a BVH file (binary data)", line=1)
    return raw.decode("utf-8-sig", errors="replace").splitlines()


def _parse_channels(tokens: _Tokens, joint: str) -> tuple[str, ...]:
    """A CHANNELS statement: count then names; 0 or 3 position and 0 or 3 rotation channels."""
    head = tokens.expect("CHANNELS")
    count_token = tokens.next("channel count")
    if not _is_count(count_token.text):
        raise InputFileError(tokens.path, f"channel count '{count_token.text}' is not an integer", count_token.line)
    if int(count_token.text) > 6:
        raise InputFileError(tokens.path, f"channel count {count_token.text} is over 6", count_token.line)
    names = []
    for _ in range(int(count_token.text)):
        token = tokens.next("channel name")
        canonical = _CANONICAL.get(token.text.lower())
        if canonical is None:
            raise InputFileError(tokens.path, f"unknown channel '{token.text}' on joint '{joint}'", token.line)
        names.append(canonical)
    for group, label in ((POSITION_CHANNELS, "position"), (_ROTATION_CHANNELS, "rotation")):
        present = [c for c in names if c in group]
        if present and sorted(present) != sorted(group):
            raise InputFileError(
                tokens.path, f"joint '{joint}' needs all three {label} channels or none, has {present}", head.line
            )
    return tuple(names)


def _parse_offset(tokens: _Tokens) -> tuple[float, float, float]:
    """OFFSET x y z."""
    tokens.expect("OFFSET")
    return (tokens.number("OFFSET x"), tokens.number("OFFSET y"), tokens.number("OFFSET z"))


def _parse_end_site(tokens: _Tokens, parent: int, out: _Hierarchy) -> None:
    """End Site { OFFSET x y z } — 'End' is already consumed."""
    tokens.expect("Site")
    tokens.expect("{")
    offset = _parse_offset(tokens)
    tokens.expect("}")
    out.end_sites.append((parent, offset))


def _parse_joint(tokens: _Tokens, parent: int, out: _Hierarchy, depth: int = 1) -> None:
    """ROOT/JOINT name { OFFSET CHANNELS (JOINT | End Site)* } — the keyword is already consumed;
    `depth` counts the joints on the path from the root, this one included."""
    keyword = tokens.items[tokens.pos - 1]
    name = tokens.rest_of_line(keyword.line)
    if not name:
        raise InputFileError(tokens.path, f"{keyword.text} without a joint name", keyword.line)
    if depth > MAX_DEPTH:
        raise InputFileError(tokens.path, f"joints nested more than {MAX_DEPTH} deep", keyword.line)
    if len(out.names) >= MAX_JOINTS:
        raise InputFileError(tokens.path, f"more than {MAX_JOINTS} joints", keyword.line)
    if name in out.names:
        raise InputFileError(tokens.path, f"duplicate joint name '{name}'", keyword.line)
    tokens.expect("{")
    index = len(out.names)
    out.names.append(name)
    out.parents.append(parent)
    out.offsets.append(_parse_offset(tokens))
    following = tokens.peek()
    out.channels.append(_parse_channels(tokens, name) if following and following.text.upper() == "CHANNELS" else ())
    while True:
        token = tokens.next("'}' closing joint " + repr(name))
        word = token.text.upper()
        if word == "}":
            return
        if word == "JOINT":
            _parse_joint(tokens, index, out, depth + 1)
        elif word == "END":
            _parse_end_site(tokens, index, out)
        else:
            raise InputFileError(tokens.path, f"unexpected '{token.text}' inside joint '{name}'", token.line)


def _parse_hierarchy(tokens: _Tokens) -> _Hierarchy:
    """HIERARCHY then one or more ROOT blocks, up to MOTION."""
    first = tokens.peek()
    if first is None or first.text.upper() != "HIERARCHY":
        line = first.line if first else 1
        raise InputFileError(tokens.path, "not a BVH file (it must start with HIERARCHY)", line=line)
    tokens.pos += 1
    out = _Hierarchy()
    while True:
        token = tokens.next("ROOT or MOTION")
        word = token.text.upper()
        if word == "ROOT":
            _parse_joint(tokens, -1, out)
        elif word == "MOTION" and out.names:
            return out
        else:
            wanted = "ROOT or MOTION" if out.names else "ROOT"
            raise InputFileError(tokens.path, f"expected {wanted}, found '{token.text}'", token.line)


def _header_value(path: Path, lines: list[str], index: int, key: str) -> str:
    """The text after `key` (e.g. 'Frames:') on line `index` (0-based), or an error naming the line."""
    if index >= len(lines):
        raise InputFileError(path, f"file ends before '{key}' (truncated?)", line=len(lines))
    text = lines[index].strip()
    normalized = " ".join(text.split())
    if not normalized.lower().startswith(key.lower()):
        raise InputFileError(path, f"expected '{key}', found '{text[:40]}'", line=index + 1)
    return normalized[len(key) :].strip()


def _first_nonempty(lines: list[str], start: int) -> int:
    """Index of the first non-blank line at or after `start`."""
    while start < len(lines) and not lines[start].strip():
        start += 1
    return start


def _parse_frames(path: Path, lines: list[str], start: int, num_channels: int) -> tuple[np.ndarray, float]:
    """Frames/Frame Time header and the data lines (trusted over the Frames count) -> (T, C) values, fps."""
    frames_line = _first_nonempty(lines, start)
    declared_text = _header_value(path, lines, frames_line, "Frames:")
    if not _is_count(declared_text):
        raise InputFileError(path, f"Frames: '{declared_text[:40]}' is not a whole number", line=frames_line + 1)
    room = os.stat(path).st_size // (2 * max(num_channels, 1))  # each value takes a digit and a separator
    if int(declared_text) > room:
        raise InputFileError(
            path,
            f"Frames: {declared_text} is more than a file of this size can hold (at most {room}; corrupt header?)",
            line=frames_line + 1,
        )
    time_line = _first_nonempty(lines, frames_line + 1)
    time_text = _header_value(path, lines, time_line, "Frame Time:")
    try:
        frame_time = float(time_text)
    except ValueError:
        raise InputFileError(path, f"Frame Time: '{time_text}' is not a number", line=time_line + 1) from None
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise InputFileError(path, f"Frame Time must be positive, got {time_text[:40]}", line=time_line + 1)
    if not 1.0 / MAX_FPS <= frame_time <= 1.0 / MIN_FPS:
        raise InputFileError(
            path,
            f"Frame Time {time_text[:40]} s is outside {1 / MAX_FPS:g}..{1 / MIN_FPS:g} s "
            f"({MIN_FPS:g} to {MAX_FPS:g} fps)",
            line=time_line + 1,
        )
    rows = [(number, line.split()) for number, line in enumerate(lines[time_line + 1 :], start=time_line + 2)]
    rows = [(number, values) for number, values in rows if values]
    if not rows:
        raise InputFileError(path, "no frame data after 'Frame Time' (truncated?)", line=len(lines))
    data = np.empty((len(rows), num_channels), dtype=np.float64)
    for i, (number, values) in enumerate(rows):
        if len(values) != num_channels:
            hint = " (file truncated?)" if i == len(rows) - 1 else ""
            raise InputFileError(path, f"frame has {len(values)} values, expected {num_channels}{hint}", line=number)
        try:
            data[i] = np.asarray(values, dtype=np.float64)
        except ValueError:
            bad = next(v for v in values if not _is_float(v))
            raise InputFileError(path, f"'{bad}' is not a number", line=number) from None
    finite = np.isfinite(data).all(axis=1)
    if not finite.all():
        number, values = rows[int(np.argmin(finite))]
        bad = next(v for v in values if not math.isfinite(float(v)))
        raise InputFileError(path, f"value '{bad}' is not finite", line=number)
    if int(declared_text) != len(rows):
        warnings.warn(
            f"{path}:{frames_line + 1}: header says {declared_text} frames, file has {len(rows)}; using {len(rows)}",
            stacklevel=3,
        )
    fps = 1.0 / frame_time
    if abs(fps - round(fps)) < 1e-4 * fps:
        fps = float(round(fps))
    return data, fps


def _is_float(text: str) -> bool:
    """Whether Python can read `text` as a float."""
    try:
        float(text)
    except ValueError:
        return False
    return True


def channel_columns(channels: tuple[tuple[str, ...], ...]) -> list[tuple[list[int], list[int], str]]:
    """Per joint: data columns of x/y/z position (or []), rotation columns and their axis order (e.g. 'ZYX')."""
    out, column = [], 0
    for names in channels:
        positions = [column + names.index(c) for c in POSITION_CHANNELS if c in names]
        rotation_names = [c for c in names if c in _ROTATION_CHANNELS]
        rotations = [column + names.index(c) for c in rotation_names]
        out.append((positions, rotations, "".join(c[0] for c in rotation_names)))
        column += len(names)
    return out


def read_bvh(path: str | os.PathLike[str]) -> Motion:
    """Read a BVH file into a Motion (local quaternions, translations, fps); InputFileError on bad input."""
    path = Path(path)
    lines = _read_lines(path)
    header_end = next((i + 1 for i, line in enumerate(lines) if line.lstrip().upper().startswith("MOTION")), len(lines))
    tokens = _Tokens(path, lines[:header_end])
    hierarchy = _parse_hierarchy(tokens)
    motion_line = tokens.items[tokens.pos - 1].line
    leftover = tokens.rest_of_line(motion_line)
    if leftover:
        raise InputFileError(path, f"unexpected '{leftover}' after MOTION", line=motion_line)
    skeleton = Skeleton(
        names=tuple(hierarchy.names),
        parents=tuple(hierarchy.parents),
        offsets=np.array(hierarchy.offsets, dtype=np.float64),
        channels=tuple(hierarchy.channels),
        end_sites=tuple(hierarchy.end_sites),
    )
    num_channels = sum(len(c) for c in skeleton.channels)
    data, fps = _parse_frames(path, lines, motion_line, num_channels)
    frames = data.shape[0]
    rotations = np.broadcast_to(quat_identity((1, 1), data), (frames, skeleton.num_joints, 4)).copy()
    positions = np.broadcast_to(skeleton.offsets, (frames, skeleton.num_joints, 3)).copy()
    for j, (pos_cols, rot_cols, order) in enumerate(channel_columns(skeleton.channels)):
        if pos_cols:
            positions[:, j] = data[:, pos_cols]
        if rot_cols:
            rotations[:, j] = euler_to_quat(np.radians(data[:, rot_cols]), order)
    return Motion(skeleton, rotations, positions, fps)


def _format_vector(values: tuple[float, ...] | np.ndarray, precision: int) -> str:
    return " ".join(f"{round(float(v), precision) + 0.0:.{precision}f}" for v in values)


def _hierarchy_lines(skeleton: Skeleton, precision: int) -> list[str]:
    """The HIERARCHY section for a skeleton, tab-indented, End Sites after child joints."""
    lines = ["HIERARCHY"]

    def joint(j: int, depth: int) -> None:
        pad = "\t" * depth
        keyword = "ROOT" if skeleton.parents[j] < 0 else "JOINT"
        lines.extend([f"{pad}{keyword} {skeleton.names[j]}", f"{pad}{{"])
        lines.append(f"{pad}\tOFFSET {_format_vector(skeleton.offsets[j], precision)}")
        if skeleton.channels[j]:
            lines.append(f"{pad}\tCHANNELS {len(skeleton.channels[j])} {' '.join(skeleton.channels[j])}")
        for child in skeleton.children(j):
            joint(child, depth + 1)
        for _, offset in (e for e in skeleton.end_sites if e[0] == j):
            site = f"{pad}\t\tOFFSET {_format_vector(offset, precision)}"
            lines.extend([f"{pad}\tEnd Site", f"{pad}\t{{", site, f"{pad}\t}}"])
        lines.append(f"{pad}}}")

    for root in skeleton.children(-1):
        joint(root, 0)
    return lines


def channel_data(motion: Motion) -> np.ndarray:
    """(T, C) channel values in file order: positions as stored, rotations as Euler degrees per joint order."""
    skeleton = motion.skeleton
    layout = channel_columns(skeleton.channels)
    data = np.zeros((motion.num_frames, sum(len(c) for c in skeleton.channels)), dtype=np.float64)
    for j, (pos_cols, rot_cols, order) in enumerate(layout):
        if pos_cols:
            data[:, pos_cols] = motion.positions[:, j]
        if rot_cols:
            data[:, rot_cols] = np.degrees(quat_to_euler(motion.rotations[:, j], order))
    return data


def format_rows(data: np.ndarray, precision: int = 6) -> str:
    """MOTION-section lines (each ending in a newline) for channel rows (T, C); one formatting call per
    FORMAT_BLOCK rows."""
    data = np.where(np.abs(data) < 0.5 * 10.0 ** (-precision), 0.0, data)
    row = " ".join([f"%.{precision}f"] * data.shape[1]) + "\n"
    blocks = (data[start : start + FORMAT_BLOCK] for start in range(0, len(data), FORMAT_BLOCK))
    return "".join(row * len(block) % tuple(block.ravel().tolist()) for block in blocks)


def bvh_header(skeleton: Skeleton, frames: int, fps: float, precision: int = 6) -> str:
    """HIERARCHY and MOTION header lines, up to and including `Frame Time:`."""
    lines = _hierarchy_lines(skeleton, precision)
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {1.0 / fps:.12g}"]
    return "\n".join(lines) + "\n"


def write_bvh(path: str | os.PathLike[str], motion: Motion, *, precision: int = 6) -> None:
    """Write a Motion as BVH with its skeleton's channel layout (decimals = `precision`), atomically.

    Joints without position (rotation) channels are written with their rest OFFSET (no rotation): other
    stored translations (rotations) of such joints are not representable in BVH and are not written.
    """
    path = Path(path)
    text = bvh_header(motion.skeleton, motion.num_frames, motion.fps, precision)
    text += format_rows(channel_data(motion), precision)
    with atomic_write(path) as stream:
        stream.write(text)
