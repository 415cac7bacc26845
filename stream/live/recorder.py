"""BVH recording of a live stream (`--record out.bvh`): each pose's channel row is appended to a
temporary data file as it is made; closing writes the header with the final frame count followed by
the rows, then renames into place — so a Ctrl-C or SIGTERM still leaves a complete, valid BVH, and
memory does not grow with the recording's length."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from gesturecast.model.core.atomic import atomic_write, check_writable, is_stream
from gesturecast.model.geometry.bvh import bvh_header, channel_data, format_rows
from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.geometry.skeleton import Motion, Skeleton, restore_joints


class BvhRecorder:
    """Records poses of `skeleton` (the model's kept joints) as BVH on `full_skeleton` (dropped joints at rest)."""

    def __init__(self, path: str | os.PathLike[str], skeleton: Skeleton, full_skeleton: Skeleton, fps: float,
                 precision: int = 5) -> None:
        self.path = Path(path)
        check_writable(self.path)
        self.skeleton, self.full_skeleton, self.fps, self.precision = skeleton, full_skeleton, fps, precision
        try:
            handle, self._rows_path = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".rows",
                                                       dir=None if is_stream(self.path) else self.path.parent)
        except OSError as exc:
            raise GesturecastError(f"{self.path}: cannot record: {exc.strerror}") from None
        self._rows = os.fdopen(handle, "w", encoding="utf-8", newline="\n")
        self.frames = 0
        self.error: str | None = None

    def add(self, local_rotations: np.ndarray, local_positions: np.ndarray) -> None:
        """Append one pose (J,4) + (J,3); a write failure (disk full) stops recording, never the stream."""
        if self.error is not None:
            return
        motion = Motion(self.skeleton, local_rotations[None], local_positions[None], self.fps)
        try:
            self._rows.write(format_rows(channel_data(restore_joints(motion, self.full_skeleton)), self.precision))
            self.frames += 1
        except OSError as exc:
            self.error = f"{self.path}: recording stopped after {self.frames} frames: {exc.strerror}"

    def close(self) -> None:
        """Write the final BVH (header + rows) under its name and delete the temporary rows file."""
        try:
            self._rows.close()
            if self.frames:
                with atomic_write(self.path) as out, open(self._rows_path, encoding="utf-8") as rows:
                    out.write(bvh_header(self.full_skeleton, self.frames, self.fps, self.precision))
                    shutil.copyfileobj(rows, out)
        except OSError as exc:
            self.error = f"{self.path}: could not write the recording: {exc.strerror}"
        finally:
            Path(self._rows_path).unlink(missing_ok=True)
