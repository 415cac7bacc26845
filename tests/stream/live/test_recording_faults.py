"""A recording on a (nearly) full disk keeps what was captured: finishing needs no second copy of the take, a disk
that fills mid-take keeps the frames before it as a valid BVH, the failure is reported at once and the run exits 1.
A real full disk is a small tmpfs (needs root and mount); the portable case is a file size limit (RLIMIT_FSIZE)."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.stream.live.recorder import BvhRecorder
from helpers.data import ARCTIC

FRAMES = 400


@pytest.fixture(scope="module")
def model() -> PretrainedModel:
    return PretrainedModel.load("default")


def _poses(model: PretrainedModel, count: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """`count` random (rotations, positions) poses of the model's kept joints, the same for every call."""
    rng = np.random.default_rng(0)
    joints = len(model.skeleton.names)
    for _ in range(count):
        rotations = rng.normal(size=(joints, 4))
        yield rotations / np.linalg.norm(rotations, axis=1, keepdims=True), rng.normal(size=(joints, 3))


def _record(model: PretrainedModel, path: Path, count: int = FRAMES) -> BvhRecorder:
    recorder = BvhRecorder(path, model.skeleton, model.full_skeleton, model.fps)
    for rotations, positions in _poses(model, count):
        recorder.add(rotations, positions)
    recorder.close()
    return recorder


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[tuple[Path, int]]:
    """A tmpfs of 64 pages mounted at tmp_path/disk (its free bytes with it); skips where mounting is impossible."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if os.geteuid() != 0:
        pytest.skip(reason="mounting a small tmpfs (a real full disk) needs root")
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={64 * 4096}", "tmpfs", str(disk)],
        capture_output=True,
        text=True,
        timeout=10,
    )
    if done.returncode != 0:
        pytest.skip(reason=f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        stats = os.statvfs(disk)
        yield disk, stats.f_bavail * stats.f_frsize
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True, timeout=10)


def test_a_take_larger_than_half_the_free_space_is_finished_whole(
    model: PretrainedModel, tmp_path: Path, small_disk: tuple[Path, int]
) -> None:
    disk, free = small_disk
    reference = _record(model, tmp_path / "reference.bvh")
    size = (tmp_path / "reference.bvh").stat().st_size
    count = int(FRAMES * 0.7 * free / size)  # about 70% of the free space: two copies would not fit
    reference = _record(model, tmp_path / "reference.bvh", count)
    assert reference.complete and 0.6 * free < (tmp_path / "reference.bvh").stat().st_size < 0.8 * free
    recorder = _record(model, disk / "take.bvh", count)
    assert recorder.complete and recorder.error is None
    assert (disk / "take.bvh").read_bytes() == (tmp_path / "reference.bvh").read_bytes()  # byte for byte
    assert os.listdir(disk) == ["take.bvh"]


def test_a_disk_filling_mid_take_keeps_the_frames_before_it(
    model: PretrainedModel, small_disk: tuple[Path, int]
) -> None:
    disk, _ = small_disk
    recorder = _record(model, disk / "take.bvh", count=2000)  # far more than fits
    assert not recorder.complete and "No space left on device" in recorder.error
    kept = read_bvh(disk / "take.bvh")
    assert 0 < recorder.frames == kept.num_frames < 2000 and np.isfinite(kept.rotations).all()
    assert f"the {recorder.frames} frames before it are saved in {disk / 'take.bvh'}" in recorder.error
    assert os.listdir(disk) == ["take.bvh"]


def _limited_to_40_kb() -> None:
    """In the child: writes past 40 kB fail with EFBIG (SIGXFSZ ignored, so the write fails instead of killing)."""
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (40_000, 40_000))


def test_stream_record_past_a_file_size_limit_keeps_the_frames_and_exits_1(tmp_path: Path) -> None:
    """A real process whose writes fail with EFBIG past 40 kB: the warning comes once while streaming, the frames
    written so far are a valid BVH, the summary says where, and the exit code is 1."""
    out = tmp_path / "rec.bvh"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "gesturecast.stream.cli",
            "stream",
            "--model",
            "default",
            "--wav",
            str(ARCTIC[0]),
            "--fast",
            "--record",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=_limited_to_40_kb,
    )
    assert done.returncode == 1, done.stderr
    assert "Traceback" not in done.stderr
    warnings = [line for line in done.stderr.splitlines() if "rec.bvh" in line]
    assert len(warnings) == 1 and "File too large; the live stream continues" in warnings[0], done.stderr
    assert "streamed 121 frames" in done.stdout, done.stdout
    kept = read_bvh(out).num_frames
    assert 0 < kept < 121 and f"the {kept} frames before it are saved in {out}" in done.stdout, done.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.bvh", "rec.face.csv"]  # the small face track fits


def test_an_avatar_whose_recording_is_incomplete_makes_the_run_exit_1(tmp_path: Path) -> None:
    avatars = tmp_path / "avatars.toml"
    avatars.write_text(
        f'[[avatar]]\nname = "a"\nwav = "{ARCTIC[0]}"\nrecord = "a.bvh"\n[[avatar]]\nname = "b"\nwav = "{ARCTIC[1]}"\n'
    )
    done = subprocess.run(
        [sys.executable, "-m", "gesturecast.stream.cli", "stream", "--avatars", str(avatars), "--fast"],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=_limited_to_40_kb,
    )
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    kept = read_bvh(tmp_path / "a.bvh").num_frames
    assert 0 < kept and f"the {kept} frames before it are saved in" in done.stdout, done.stdout
