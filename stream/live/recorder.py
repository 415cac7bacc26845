"""BVH recording of a live stream (`--record out.bvh`): rows are written, as each pose is made, to a temporary
sibling of the output that starts with room for the header; closing writes the header with the final frame
count, moves the rows up against it in place and renames the file into place. Finishing needs no second copy
(a nearly full disk still keeps the take), a full disk mid-take keeps every frame written before it, a Ctrl-C
or SIGTERM still leaves a complete, valid BVH, and memory does not grow with the recording's length."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from gesturecast.model.core.atomic import check_writable, is_stream
from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.geometry.bvh import bvh_header, channel_data, format_rows
from gesturecast.model.geometry.skeleton import Motion, Skeleton, restore_joints

#: Digits reserved for the frame count in the header's room (a count of any length fits).
COUNT_DIGITS = 20
#: Bytes moved per read/write while closing.
CHUNK = 1 << 20


class BvhRecorder:
    """Records poses of `skeleton` (the model's kept joints) as BVH on `full_skeleton` (dropped joints at rest).
    `error` says why the recording is incomplete (None while it is whole); `complete` is its negation."""

    def __init__(self, path: str | os.PathLike[str], skeleton: Skeleton, full_skeleton: Skeleton, fps: float,
                 precision: int = 5) -> None:
        self.path = Path(path)
        check_writable(self.path)
        self.skeleton, self.full_skeleton, self.fps, self.precision = skeleton, full_skeleton, fps, precision
        self._stream = is_stream(self.path)
        target = Path(os.path.realpath(self.path)) if self.path.is_symlink() else self.path
        self._room = len(bvh_header(full_skeleton, 0, fps, precision).encode()) + COUNT_DIGITS
        try:
            self._fd, self._temporary = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp",
                                                         dir=None if self._stream else target.parent)
        except OSError as exc:
            raise GesturecastError(f"{self.path}: cannot record: {exc.strerror}") from None
        self._target, self._end = target, self._room  # rows start after the header's room (a hole until closing)
        self.frames = 0
        self.error: str | None = None

    @property
    def complete(self) -> bool:
        """Whether every pose handed to `add` was recorded and the file was finished."""
        return self.error is None

    def add(self, local_rotations: np.ndarray, local_positions: np.ndarray) -> None:
        """Append one pose (J,4) + (J,3); a write failure (disk full) stops recording, never the stream, and
        keeps the frames written before it."""
        if self.error is not None:
            return
        motion = Motion(self.skeleton, local_rotations[None], local_positions[None], self.fps)
        row = format_rows(channel_data(restore_joints(motion, self.full_skeleton)), self.precision).encode()
        try:
            _write_all(self._fd, row, self._end)
        except OSError as exc:
            self.error = f"{self.path}: recording stopped after {self.frames} frames: {exc.strerror}"
            return
        self._end += len(row)
        self.frames += 1

    def close(self) -> None:
        """Finish the BVH (header + rows) under its name; without frames, leave nothing. If it cannot be finished,
        the captured rows stay in the temporary file and `error` says where."""
        if self._fd < 0:
            return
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
            self.error = (f"{self.path}: could not finish the recording: {exc.strerror}; what was captured "
                          f"({self.frames} frames) is left in {self._temporary}")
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


def _write_all(fd: int, data: bytes, offset: int) -> None:
    """Write all of `data` at `offset` (a short write is continued; a failure raises OSError)."""
    view = memoryview(data)
    while view:
        written = os.pwrite(fd, view, offset)
        if written == 0:
            raise OSError(28, os.strerror(28))
        view, offset = view[written:], offset + written

