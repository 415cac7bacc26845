"""The face track beside a recording: one CSV row per frame, under a temporary name until closed, nothing left
without frames, and a failed write that stops the track (never the stream) and says so."""

from __future__ import annotations

import csv
import errno
import os
from pathlib import Path

import numpy as np
import pytest

from gesturecast.model.core.expressions import FACE_NAMES
from gesturecast.stream.live.face_track import BLOCK, FaceTrack, face_track_path


def test_one_row_per_frame_renamed_into_place(tmp_path: Path) -> None:
    path = face_track_path(tmp_path / "take.bvh")
    assert path == tmp_path / "take.face.csv"
    track = FaceTrack(path, FACE_NAMES)
    values = np.random.default_rng(0).uniform(size=(3 * BLOCK + 5, len(FACE_NAMES)))
    for index, row in enumerate(values):
        track.add(index, index / 30, row)
    assert not path.exists() and len(list(tmp_path.iterdir())) == 1  # only the temporary file so far
    track.close()
    assert track.error is None and track.frames == len(values)
    assert [p.name for p in tmp_path.iterdir()] == ["take.face.csv"]
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["frame", "time", *FACE_NAMES]
    assert [int(row[0]) for row in rows[1:]] == list(range(len(values)))
    np.testing.assert_allclose([[float(v) for v in row[2:]] for row in rows[1:]], values, atol=5e-5)


def test_nothing_is_left_without_frames(tmp_path: Path) -> None:
    FaceTrack(tmp_path / "take.face.csv", FACE_NAMES).close()
    assert list(tmp_path.iterdir()) == []


def test_a_failed_write_stops_the_track_and_says_so(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    track = FaceTrack(tmp_path / "take.face.csv", FACE_NAMES)
    for index in range(BLOCK):
        track.add(index, index / 30, np.zeros(len(FACE_NAMES)))

    def full(fd: int, data: bytes) -> int:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "write", full)
    for index in range(BLOCK, 3 * BLOCK):
        track.add(index, index / 30, np.zeros(len(FACE_NAMES)))
    monkeypatch.undo()
    track.close()
    assert track.frames == BLOCK and "No space left on device" in track.error
    with open(tmp_path / "take.face.csv") as handle:
        assert len(handle.read().splitlines()) == 1 + BLOCK
