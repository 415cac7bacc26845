"""The atomic writer never replaces what is not a regular file: FIFOs and character devices are written in
place, block devices refused, symbolic links kept (their target is written)."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from gesturecast.model.core.atomic import atomic_write, check_writable
from gesturecast.model.core.errors import InputFileError
from gesturecast.model.geometry.bvh import read_bvh


def _mknod(path: Path, kind: int, device: int) -> None:
    """A real device node in tmp_path; skip where this user may not make one."""
    try:
        os.mknod(path, kind | 0o666, device)
    except PermissionError:
        pytest.skip(reason="os.mknod needs root (CAP_MKNOD) here")


def test_regular_file_is_replaced_whole(tmp_path: Path) -> None:
    target = tmp_path / "out.txt"
    target.write_text("old")
    with atomic_write(target) as stream:
        stream.write("new")
    assert target.read_text() == "new" and os.listdir(tmp_path) == ["out.txt"]


def test_fifo_is_written_in_place_not_replaced(tmp_path: Path) -> None:
    fifo = tmp_path / "out.bvh"
    os.mkfifo(fifo)
    received: list[bytes] = []
    reader = threading.Thread(target=lambda: received.append(fifo.read_bytes()), daemon=True)
    reader.start()
    check_writable(fifo)
    with atomic_write(fifo) as stream:
        stream.write("HIERARCHY\n")
    reader.join(timeout=10)
    assert received == [b"HIERARCHY\n"]
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and os.listdir(tmp_path) == ["out.bvh"]


def test_character_device_is_written_in_place_not_replaced(tmp_path: Path) -> None:
    null = tmp_path / "null"
    _mknod(null, stat.S_IFCHR, os.makedev(1, 3))  # the numbers of /dev/null
    check_writable(null)
    with atomic_write(null, "wb") as stream:
        stream.write(b"x" * 1000)
    info = os.stat(null)
    assert stat.S_ISCHR(info.st_mode) and info.st_rdev == os.makedev(1, 3)
    assert os.listdir(tmp_path) == ["null"]


def test_full_device_write_error_names_it(tmp_path: Path) -> None:
    full = tmp_path / "full"
    _mknod(full, stat.S_IFCHR, os.makedev(1, 7))  # the numbers of /dev/full
    with pytest.raises(OSError) as caught:
        with atomic_write(full) as stream:
            stream.write("x" * 100_000)
    assert caught.value.filename == str(full)
    assert stat.S_ISCHR(os.stat(full).st_mode)


def test_block_device_is_refused_and_kept(tmp_path: Path) -> None:
    disk = tmp_path / "disk"
    _mknod(disk, stat.S_IFBLK, os.makedev(7, 200))  # a loop device number: never opened
    with pytest.raises(InputFileError, match="disk: cannot write: it is a block device"):
        check_writable(disk)
    with pytest.raises(InputFileError, match="block device"):
        with atomic_write(disk) as stream:
            stream.write("x")
    assert stat.S_ISBLK(os.stat(disk).st_mode) and os.listdir(tmp_path) == ["disk"]


def test_symlink_stays_and_its_target_is_written(tmp_path: Path) -> None:
    (tmp_path / "real").mkdir()
    target = tmp_path / "real" / "take.bvh"
    target.write_text("old")
    link = tmp_path / "link.bvh"
    link.symlink_to(target)
    with atomic_write(link) as stream:
        stream.write("new")
    assert link.is_symlink() and target.read_text() == "new" and os.listdir(tmp_path / "real") == ["take.bvh"]


def test_folder_is_refused(tmp_path: Path) -> None:
    with pytest.raises(InputFileError, match="cannot write: it is a folder"):
        check_writable(tmp_path)


def _generate(tmp_path: Path, out: Path) -> subprocess.Popen:
    """`gesturecast generate` with the shipped model on one second of noise, as a real process."""
    wav = tmp_path / "speech.wav"
    sf.write(wav, np.random.default_rng(0).normal(0, 0.1, 16000).astype(np.float32), 16000)
    return subprocess.Popen(
        [sys.executable, "-m", "gesturecast.stream.cli", "generate", "--wav", str(wav), "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_generate_streams_a_bvh_into_a_fifo(tmp_path: Path) -> None:
    fifo = tmp_path / "out.bvh"
    os.mkfifo(fifo)
    process = _generate(tmp_path, fifo)
    try:
        text = fifo.read_text()  # blocks until the process opens the FIFO, ends when it closes it
        _, err = process.communicate(timeout=120)
    finally:
        process.kill()
    assert process.returncode == 0, err
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and sorted(os.listdir(tmp_path)) == ["out.bvh", "speech.wav"]
    (tmp_path / "received.bvh").write_text(text)
    assert read_bvh(tmp_path / "received.bvh").num_frames in (30, 31)  # one second at 30 fps, whole and valid


def test_generate_onto_a_device_node_keeps_it(tmp_path: Path) -> None:
    null = tmp_path / "null"
    _mknod(null, stat.S_IFCHR, os.makedev(1, 3))
    process = _generate(tmp_path, null)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 0, err
    assert stat.S_ISCHR(os.stat(null).st_mode) and sorted(os.listdir(tmp_path)) == ["null", "speech.wav"]
