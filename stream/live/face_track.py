"""The face's track beside a BVH recording (`--record take.bvh` also writes `take.face.csv`): one CSV row per
recorded frame, `frame,time,` then the face channels (VRM 1.0 expression names), the frame index the same as the
BVH row's. Rows are buffered BLOCK at a time in a preallocated array and written to a temporary sibling, renamed
into place on `close`, so a failure or Ctrl-C never leaves a half-written track under the final name and memory does
not grow with the take's length. A failed write (a full disk) stops the track, never the stream."""

from __future__ import annotations

import io
import os
import tempfile
from pathlib import Path

import numpy as np

from gesturecast.model.core.errors import GesturecastError

#: Rows formatted and written together.
BLOCK = 16
#: Digits after the point of every value.
PRECISION = 4


def face_track_path(record: str | os.PathLike[str]) -> Path:
    """Where the face track of a BVH recording goes: beside it, `NAME.face.csv`."""
    path = Path(record)
    return path.with_name(f"{path.stem}.face.csv")


class FaceTrack:
    """Writes the face values of recorded frames as CSV; `frames` counts the rows written, `error` says why the
    track is incomplete (None while it is whole)."""

    def __init__(self, path: str | os.PathLike[str], names: tuple[str, ...]) -> None:
        self.path = Path(path)
        try:
            self._fd, self._temporary = tempfile.mkstemp(
                prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent
            )
        except OSError as exc:
            raise GesturecastError(f"{self.path}: cannot record the face: {exc.strerror}") from None
        self._rows = np.zeros((BLOCK, 2 + len(names)))
        self._pending = 0
        self.frames = 0
        self.error: str | None = None
        self._write(("frame,time," + ",".join(names) + "\n").encode())

    def add(self, index: int, time: float, values: np.ndarray) -> None:
        """Append one frame's row (written every BLOCK rows)."""
        if self.error is not None:
            return
        row = self._rows[self._pending]
        row[0], row[1] = index, time
        row[2:] = values
        self._pending += 1
        if self._pending == BLOCK:
            self._flush()

    def _flush(self) -> None:
        """Write the buffered rows."""
        rows, count, self._pending = self._rows[: self._pending], self._pending, 0
        text = io.StringIO()
        np.savetxt(text, rows[:, 1:], fmt=f"%.{PRECISION}f", delimiter=",")
        lines = text.getvalue().splitlines()
        out = "".join(f"{int(frame)},{line}\n" for frame, line in zip(rows[:, 0], lines))
        if self._write(out.encode()):
            self.frames += count

    def _write(self, data: bytes) -> bool:
        """Write all of `data`; on a failure set `error` and return False."""
        view = memoryview(data)
        try:
            while view:
                view = view[os.write(self._fd, view) :]
        except OSError as exc:
            self.error = f"{self.path}: face track stopped after {self.frames} frames: {exc.strerror}"
            return False
        return True

    def close(self) -> None:
        """Write the last rows and rename the track into place (nothing is left without a recorded frame)."""
        if self._fd < 0:
            return
        if self._pending and self.error is None:
            self._flush()
        try:
            if self.frames:
                mask = os.umask(0)
                os.umask(mask)
                os.fchmod(self._fd, 0o666 & ~mask)
                os.replace(self._temporary, self.path)
                self._temporary = ""
        except OSError as exc:
            self.error = f"{self.path}: could not finish the face track: {exc.strerror}"
        finally:
            os.close(self._fd)
            self._fd = -1
            if self._temporary:
                Path(self._temporary).unlink(missing_ok=True)
