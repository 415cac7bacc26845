"""BVH recording of a live stream (`--record out.bvh`): poses are buffered BLOCK frames at a time in preallocated
arrays, turned into channel rows for the whole block at once (one Euler conversion per rotation order, one
formatting call) and written to a temporary sibling of the output that starts with room for the header; closing
writes the last rows and the header with the final frame count, moves the rows up against it in place and renames
the file into place. The bytes are those of the offline writer (`write_bvh`) for the same motion. Finishing needs no
second copy (a nearly full disk still keeps the take), a full disk mid-take keeps every whole row written before it
and is seen within BLOCK frames, a Ctrl-C or SIGTERM still leaves a complete, valid BVH, and memory does not grow
with the recording's length. On a skeleton whose finger joints the model drops, the stream's procedural fingers can
be recorded into them (`finger_joints`)."""

from __future__ import annotations

import errno
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gesturecast.model.core.atomic import check_writable, is_stream
from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.geometry.bvh import bvh_header, channel_columns, channel_data, format_rows
from gesturecast.model.geometry.rotations import quat_identity, quat_to_euler
from gesturecast.model.geometry.skeleton import Motion, Skeleton, restore_joints, restore_plan

#: Digits reserved for the frame count in the header's room (a count of any length fits).
COUNT_DIGITS = 20
#: Bytes moved per read/write while closing.
CHUNK = 1 << 20
#: Frames converted and written together (about half a second at 30 fps: a failing write is seen that soon).
BLOCK = 16


class BlockRows:
    """Channel rows of `full_skeleton` for blocks of poses of `skeleton`'s joints, with the values that
    `channel_data(restore_joints(motion, full_skeleton))` gives: fill `rotations` / `positions` (and `fingers`, the
    local rotations of the finger bones, when `finger_joints` pairs finger bone k with a dropped joint j of
    `full_skeleton`), then `text`."""

    def __init__(
        self,
        skeleton: Skeleton,
        full_skeleton: Skeleton,
        fps: float,
        precision: int,
        block: int,
        finger_joints: Sequence[tuple[int, int]] = (),
    ) -> None:
        self.precision = precision
        indices, self._chains = restore_plan(skeleton, full_skeleton)
        count = skeleton.num_joints
        rest = Motion(skeleton, quat_identity((1, count), np.zeros(1)), skeleton.offsets[None], fps)
        template = channel_data(restore_joints(rest, full_skeleton))[0]  # dropped joints' constant channels
        self._data = np.broadcast_to(template, (block, len(template))).copy()
        self.rotations = np.zeros((block, count, 4))
        self.positions = np.zeros((block, count, 3))
        slot = {j: i for i, j in enumerate(indices.tolist())}
        position_joints, position_columns, orders = [], [], {}
        for j, (pos_cols, rot_cols, order) in enumerate(channel_columns(full_skeleton.channels)):
            if j in slot and pos_cols:
                position_joints.append(slot[j])
                position_columns.append(pos_cols)
            if j in slot and rot_cols:
                joints, columns = orders.setdefault(order, ([], []))
                joints.append(slot[j])
                columns.append(rot_cols)
        self._position_joints = np.array(position_joints, dtype=np.int64)
        self._position_columns = np.array(position_columns, dtype=np.int64).reshape(-1, 3)
        self._orders = [(order, np.array(joints), np.array(columns)) for order, (joints, columns) in orders.items()]
        self.fingers = np.zeros((block, max((k for k, _ in finger_joints), default=-1) + 1, 4))
        self.fingers[..., 0] = 1.0
        layout = channel_columns(full_skeleton.channels)
        finger_orders: dict[str, tuple[list[int], list[list[int]]]] = {}
        for k, j in finger_joints:
            if j in slot:
                raise GesturecastError(f"finger joint {full_skeleton.names[j]} is one the model generates")
            _, rot_cols, order = layout[j]
            if rot_cols:
                bones, columns = finger_orders.setdefault(order, ([], []))
                bones.append(k)
                columns.append(rot_cols)
        self._finger_orders = [(o, np.array(b), np.array(c)) for o, (b, c) in finger_orders.items()]

    def text(self, frames: int) -> str:
        """The MOTION lines of the first `frames` buffered poses."""
        data = self._data[:frames]
        if len(self._position_joints):
            data[:, self._position_columns] = (
                self.positions[:frames, self._position_joints] - self._chains[self._position_joints]
            )
        for order, joints, columns in self._orders:
            data[:, columns] = np.degrees(quat_to_euler(self.rotations[:frames, joints], order))
        for order, bones, columns in self._finger_orders:
            data[:, columns] = np.degrees(quat_to_euler(self.fingers[:frames, bones], order))
        return format_rows(data, self.precision)


class BvhRecorder:
    """Records poses of `skeleton` (the model's kept joints) as BVH on `full_skeleton` (dropped joints at rest, but
    for the finger joints of `finger_joints`, which take the finger rotations handed to `add`).
    `frames` counts the rows written so far (up to BLOCK poses may wait in the buffer until the next write or
    `close`); `error` says why the recording is incomplete (None while it is whole); `complete` is its negation."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        skeleton: Skeleton,
        full_skeleton: Skeleton,
        fps: float,
        precision: int = 5,
        finger_joints: Sequence[tuple[int, int]] = (),
    ) -> None:
        self.path = Path(path)
        check_writable(self.path)
        self.skeleton, self.full_skeleton, self.fps, self.precision = skeleton, full_skeleton, fps, precision
        self._stream = is_stream(self.path)
        target = Path(os.path.realpath(self.path)) if self.path.is_symlink() else self.path
        self._room = len(bvh_header(full_skeleton, 0, fps, precision).encode()) + COUNT_DIGITS
        try:
            self._fd, self._temporary = tempfile.mkstemp(
                prefix=f".{target.name}.", suffix=".tmp", dir=None if self._stream else target.parent
            )
        except OSError as exc:
            raise GesturecastError(f"{self.path}: cannot record: {exc.strerror}") from None
        self._target, self._end = target, self._room  # rows start after the header's room (a hole until closing)
        self._rows = BlockRows(skeleton, full_skeleton, fps, precision, BLOCK, finger_joints)
        self._pending = 0
        self.frames = 0
        self.error: str | None = None

    @property
    def complete(self) -> bool:
        """Whether every pose handed to `add` was recorded and the file was finished."""
        return self.error is None

    def add(self, local_rotations: np.ndarray, local_positions: np.ndarray, fingers: np.ndarray | None = None) -> None:
        """Append one pose (J,4) + (J,3), with the finger bones' local rotations (N,4) when recording fingers (None
        keeps them at rest); every BLOCK poses the block is written. A write failure (disk full) stops recording,
        never the stream, and keeps the whole rows written before it."""
        if self.error is not None:
            return
        self._rows.rotations[self._pending] = local_rotations
        self._rows.positions[self._pending] = local_positions
        if fingers is not None and self._rows.fingers.shape[1]:
            self._rows.fingers[self._pending] = fingers[: self._rows.fingers.shape[1]]
        elif self._rows.fingers.shape[1]:
            self._rows.fingers[self._pending] = quat_identity((self._rows.fingers.shape[1],))
        self._pending += 1
        if self._pending == BLOCK:
            self._write_block()

    def _write_block(self) -> None:
        """Write the buffered poses' rows after those already written; on a failure count the whole rows that
        made it and set `error`."""
        rows = self._rows.text(self._pending).encode()
        count, self._pending = self._pending, 0
        try:
            _write_all(self._fd, rows, self._end)
        except _WriteFailed as exc:
            whole = rows.rfind(b"\n", 0, exc.written) + 1  # bytes up to the last complete row
            self._end += whole
            self.frames += rows.count(b"\n", 0, whole)
            self.error = f"{self.path}: recording stopped after {self.frames} frames: {exc.strerror}"
            return
        self._end += len(rows)
        self.frames += count

    def close(self) -> None:
        """Finish the BVH (header + rows) under its name; without frames, leave nothing. If it cannot be finished,
        the captured rows stay in the temporary file and `error` says where."""
        if self._fd < 0:
            return
        if self._pending and self.error is None:
            self._write_block()
        try:
            if self.frames:
                header = bvh_header(self.full_skeleton, self.frames, self.fps, self.precision).encode()
                if self._stream:
                    self._copy_to_stream(header)
                else:
                    self._finish_in_place(header)
            if self.error is not None and self.frames:
                self.error += f"; the {self.frames} frames before it are saved in {self.path}"
        except OSError as exc:
            self.error = (
                f"{self.path}: could not finish the recording: {exc.strerror}; what was captured "
                f"({self.frames} frames) is left in {self._temporary}"
            )
            self._temporary = ""
        finally:
            os.close(self._fd)
            self._fd = -1
            if self._temporary:
                Path(self._temporary).unlink(missing_ok=True)

    def _finish_in_place(self, header: bytes) -> None:
        """Move the rows up against the header in the same file (no second copy), then rename it into place."""
        rows, read, write = self._end - self._room, self._room, len(header)
        while read < self._end:
            chunk = os.pread(self._fd, min(CHUNK, self._end - read), read)
            _write_all(self._fd, chunk, write)
            read, write = read + len(chunk), write + len(chunk)
        os.ftruncate(self._fd, len(header) + rows)
        _write_all(self._fd, header, 0)
        mask = os.umask(0)
        os.umask(mask)
        os.fchmod(self._fd, 0o666 & ~mask)
        os.replace(self._temporary, self._target)
        self._temporary = ""

    def _copy_to_stream(self, header: bytes) -> None:
        """Write header and rows into a FIFO or character device (never replaced by a regular file)."""
        with open(self.path, "wb") as out:
            out.write(header)
            read = self._room
            while read < self._end:
                chunk = os.pread(self._fd, min(CHUNK, self._end - read), read)
                out.write(chunk)
                read += len(chunk)


class _WriteFailed(OSError):
    """A write that failed after `written` bytes of its data reached the file."""

    def __init__(self, error: OSError, written: int) -> None:
        super().__init__(error.errno, error.strerror)
        self.written = written


def _write_all(fd: int, data: bytes, offset: int) -> None:
    """Write all of `data` at `offset` (a short write is continued; a failure raises _WriteFailed)."""
    view, done = memoryview(data), 0
    while done < len(view):
        try:
            written = os.pwrite(fd, view[done:], offset + done)
        except OSError as exc:
            raise _WriteFailed(exc, done) from None
        if written == 0:
            raise _WriteFailed(OSError(errno.ENOSPC, os.strerror(errno.ENOSPC)), done)
        done += written
