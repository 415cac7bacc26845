"""Hostile BVH files, each made here, are refused with one InputFileError naming the file, before they can
exhaust the stack or memory or block the reader."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from gesturecast.model.core.errors import InputFileError
from gesturecast.model.geometry.bvh import MAX_DEPTH, MAX_JOINTS, read_bvh

_ROOT = "ROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n"
_FRAME = "0 0 0 0 0 0\n"


def _bvh(path: Path, frames: str = "Frames: 2", frame_time: str = "Frame Time: 0.033333", rows: int = 2) -> Path:
    path.write_text(f"HIERARCHY\n{_ROOT}}}\nMOTION\n{frames}\n{frame_time}\n" + _FRAME * rows)
    return path


def _refused(path: Path, problem: str) -> str:
    with pytest.raises(InputFileError) as caught:
        read_bvh(path)
    message = str(caught.value)
    assert message.startswith(f"{path}") and problem in message and "\n" not in message, message
    return message


def test_a_sane_file_still_reads(tmp_path: Path) -> None:
    motion = read_bvh(_bvh(tmp_path / "ok.bvh"))
    assert motion.num_frames == 2 and motion.fps == 30.0


def test_ten_thousand_deep_chain_is_refused_not_a_recursion_error(tmp_path: Path) -> None:
    depth = 10_000
    opening = "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\n" for i in range(depth))
    path = tmp_path / "deep.bvh"
    path.write_text(
        f"HIERARCHY\n{_ROOT}{opening}" + "}\n" * (depth + 1) + "MOTION\nFrames: 1\nFrame Time: 0.1\n" + _FRAME
    )
    _refused(path, f"joints nested more than {MAX_DEPTH} deep")


def test_too_many_joints_is_refused(tmp_path: Path) -> None:
    siblings = "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\n}}\n" for i in range(MAX_JOINTS + 10))
    path = tmp_path / "wide.bvh"
    path.write_text(f"HIERARCHY\n{_ROOT}{siblings}}}\nMOTION\nFrames: 1\nFrame Time: 0.1\n{_FRAME}")
    _refused(path, f"more than {MAX_JOINTS} joints")


@pytest.mark.parametrize("frame_time", ["100000", "1e-320", "1e-9", "5"])
def test_absurd_frame_times_are_refused(tmp_path: Path, frame_time: str) -> None:
    _refused(_bvh(tmp_path / "time.bvh", frame_time=f"Frame Time: {frame_time}"), "fps)")


def test_frame_count_beyond_the_file_size_is_refused(tmp_path: Path) -> None:
    _refused(_bvh(tmp_path / "count.bvh", frames="Frames: 999999999999"), "more than a file of this size can hold")


@pytest.mark.parametrize("count", ["9" * 5000, "\u00b2"])  # int() refuses both: over 4300 digits, a superscript
def test_frame_counts_int_cannot_read_are_refused(tmp_path: Path, count: str) -> None:
    _refused(_bvh(tmp_path / "count.bvh", frames=f"Frames: {count}"), "is not a whole number")


def test_huge_channel_count_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "channels.bvh"
    path.write_text(f"HIERARCHY\nROOT Hips\n{{\nOFFSET 0 0 0\nCHANNELS {'9' * 5000} Xposition\n}}\nMOTION\n")
    _refused(path, "is not an integer")


def test_fifo_is_refused_without_opening_it(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe.bvh"
    os.mkfifo(fifo)
    outcome: list[BaseException] = []

    def read() -> None:
        try:
            read_bvh(fifo)
        except InputFileError as exc:
            outcome.append(exc)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    reader.join(timeout=10)
    if reader.is_alive():  # unblock the reader stuck in open() so the test process can end
        with open(fifo, "w"):
            pass
        pytest.fail("read_bvh opened the FIFO and blocked")
    assert outcome and "pipe.bvh: cannot read: it is a FIFO, not a regular file" in str(outcome[0])


def test_folder_is_refused(tmp_path: Path) -> None:
    folder = tmp_path / "takes.bvh"
    folder.mkdir()
    _refused(folder, "cannot read: it is a folder")
