"""The block recorder writes the same bytes as the per-frame path it replaced (a Motion per pose, restore_joints,
channel_data, one formatted row) and as the offline writer, on the humanoid and on the ZEGGS skeleton with its
dropped joints restored; a failing write keeps the whole rows before it."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from gesturecast.model.geometry.bvh import bvh_header, read_bvh, write_bvh
from gesturecast.model.geometry.humanoid import humanoid_skeleton
from gesturecast.model.geometry.skeleton import Motion, Skeleton, drop_joints_matching, restore_joints
from gesturecast.model.nets.config import DataConfig
from gesturecast.stream.live import recorder as recorder_module
from gesturecast.stream.live.recorder import BLOCK, BvhRecorder
from gesturecast.stream.tools.bench.zeggs import zeggs_like_skeleton
from helpers.bvh_reference import reference_row

FPS = 30.0


def _reference_bytes(
    subset: Skeleton, full: Skeleton, rotations: np.ndarray, positions: np.ndarray, precision: int = 5
) -> bytes:
    """The file the per-frame recorder wrote: its header, then one reference row per pose."""
    rows = b"".join(reference_row(subset, full, q, p, FPS, precision) for q, p in zip(rotations, positions))
    return bvh_header(full, len(rotations), FPS, precision).encode() + rows


def _poses(skeleton: Skeleton, frames: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Random unit quaternions and translations, with identities, gimbal-lock turns and tiny values mixed in."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(frames, skeleton.num_joints, 4))
    q[::7, ::3] = [1.0, 0.0, 0.0, 0.0]
    q[1::7, ::2] = [np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0]  # 90 degrees about Y: the middle angle of ZYX / ZXY
    q[2::7, 1::2] = [np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    p = skeleton.offsets + rng.normal(scale=5.0, size=(frames, skeleton.num_joints, 3))
    p[3::5] = rng.normal(scale=1e-5, size=p[3::5].shape)  # around the rounding of 5 decimals, and -0.0
    return q.astype(np.float32), p.astype(np.float32)


def _record(path: Path, subset: Skeleton, full: Skeleton, rotations: np.ndarray, positions: np.ndarray) -> bytes:
    recorder = BvhRecorder(path, subset, full, FPS)
    for q, p in zip(rotations, positions):
        recorder.add(q, p)
    recorder.close()
    assert recorder.complete and recorder.frames == len(rotations)
    return path.read_bytes()


@pytest.mark.parametrize("frames", [1, BLOCK - 1, BLOCK, 3 * BLOCK + 5])
def test_the_humanoid_recording_is_byte_identical_to_the_per_frame_path(tmp_path: Path, frames: int) -> None:
    full = humanoid_skeleton()
    motion = drop_joints_matching(Motion(full, *_poses(full, 2), FPS), ["*Toes", "LeftHand"])
    subset = motion.skeleton
    rotations, positions = _poses(subset, frames)
    written = _record(tmp_path / "take.bvh", subset, full, rotations, positions)
    assert written == _reference_bytes(subset, full, rotations, positions)
    offline = tmp_path / "offline.bvh"
    write_bvh(offline, restore_joints(Motion(subset, rotations, positions, FPS), full), precision=5)
    assert written == offline.read_bytes()


def test_a_zeggs_shaped_recording_is_byte_identical(tmp_path: Path) -> None:
    full = zeggs_like_skeleton()
    subset = drop_joints_matching(Motion(full, *_poses(full, 2), FPS), DataConfig().drop).skeleton
    assert (full.num_joints, subset.num_joints) == (75, 24)
    rotations, positions = _poses(subset, 2 * BLOCK + 3, seed=1)
    written = _record(tmp_path / "take.bvh", subset, full, rotations, positions)
    assert written == _reference_bytes(subset, full, rotations, positions)


def test_the_zeggs_take_recorded_through_its_kept_joints_is_byte_identical(tmp_path: Path, zeggs_dir: Path) -> None:
    """The real take's skeleton and motion: 24 joints kept by the paper's drop list, 51 restored on output."""
    take = read_bvh(zeggs_dir / "067_Speech_2_x_1_0.bvh")
    kept = drop_joints_matching(take, DataConfig().drop)
    assert (take.skeleton.num_joints, kept.skeleton.num_joints) == (75, 24)
    rotations, positions = kept.rotations[:300], kept.positions[:300]
    written = _record(tmp_path / "take.bvh", kept.skeleton, take.skeleton, rotations, positions)
    assert written == _reference_bytes(kept.skeleton, take.skeleton, rotations, positions)
    like = zeggs_like_skeleton()
    assert (like.names, like.parents, like.channels) == (
        take.skeleton.names,
        take.skeleton.parents,
        take.skeleton.channels,
    )


def test_a_write_failing_mid_block_keeps_the_whole_rows_before_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    full = humanoid_skeleton()
    rotations, positions = _poses(full, 2 * BLOCK)
    reference = _reference_bytes(full, full, rotations, positions)
    header = len(bvh_header(full, 2 * BLOCK, FPS, 5).encode())
    row = len(reference[header:].split(b"\n")[0]) + 1
    real_pwrite, budget = os.pwrite, [BLOCK * row + 2 * row + row // 2]  # the second block fails in its third row

    def pwrite(fd: int, data: memoryview, offset: int) -> int:
        if budget[0] <= 0:
            raise OSError(28, os.strerror(28))
        written = real_pwrite(fd, data[: budget[0]], offset)
        budget[0] -= written
        return written

    monkeypatch.setattr(recorder_module.os, "pwrite", pwrite)
    recorder = BvhRecorder(tmp_path / "take.bvh", full, full, FPS)
    for q, p in zip(rotations, positions):
        recorder.add(q, p)
    assert recorder.frames == BLOCK + 2 and "recording stopped after 18 frames: No space left" in recorder.error
    budget[0] = 1 << 30
    recorder.close()
    kept = read_bvh(tmp_path / "take.bvh")
    assert kept.num_frames == BLOCK + 2
    expected = _reference_bytes(full, full, rotations[: BLOCK + 2], positions[: BLOCK + 2])
    assert (tmp_path / "take.bvh").read_bytes() == expected
