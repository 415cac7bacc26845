"""The BVH recorder's cost per frame, the per-frame path it replaced (tests/helpers/bvh_reference.py: a Motion per
pose, restore_joints, channel_data, one row, one pwrite) against the block recorder, alternating in one process on
the same poses, on the ZEGGS take's skeleton (24 joints kept, 75 written) or, without the data, the ZEGGS-shaped one.

    python scripts/recorder_ab.py [--bvh /work/shared/data/zeggs/067_Speech_2_x_1_0.bvh] [--frames 600 --rounds 7]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gesturecast.model.core.threads import set_threads
from gesturecast.model.geometry.bvh import bvh_header, read_bvh
from gesturecast.model.geometry.skeleton import Motion, Skeleton, drop_joints_matching
from gesturecast.model.nets.config import DataConfig
from gesturecast.stream.live.recorder import BvhRecorder
from gesturecast.stream.tools.bench.zeggs import zeggs_like_skeleton

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from helpers.bvh_reference import reference_row  # noqa: E402

FPS = 30.0


def per_frame(path: Path, subset: Skeleton, full: Skeleton, rotations: np.ndarray, positions: np.ndarray) -> float:
    """Seconds per frame of the old path: one reference row and one pwrite per pose."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    end = len(bvh_header(full, 0, FPS, 5).encode()) + 20
    start = time.perf_counter()
    for q, p in zip(rotations, positions):
        row = reference_row(subset, full, q, p, FPS)
        os.pwrite(fd, row, end)
        end += len(row)
    elapsed = time.perf_counter() - start
    os.close(fd)
    return elapsed / len(rotations)


def block(path: Path, subset: Skeleton, full: Skeleton, rotations: np.ndarray, positions: np.ndarray) -> float:
    """Seconds per frame of the block recorder: every add and the close (which writes the header and moves rows)."""
    start = time.perf_counter()
    recorder = BvhRecorder(path, subset, full, FPS)
    for q, p in zip(rotations, positions):
        recorder.add(q, p)
    recorder.close()
    return (time.perf_counter() - start) / len(rotations)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bvh", help="a ZEGGS take (default: random poses on the ZEGGS-shaped skeleton)")
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()
    set_threads(1)
    if args.bvh:
        take = read_bvh(args.bvh)
    else:
        full = zeggs_like_skeleton()
        rng = np.random.default_rng(0)
        q = rng.normal(size=(args.frames, full.num_joints, 4))
        take = Motion(
            full,
            q / np.linalg.norm(q, axis=-1, keepdims=True),
            full.offsets + rng.normal(size=(args.frames, full.num_joints, 3)),
            FPS,
        )
    kept = drop_joints_matching(take, DataConfig().drop)
    rotations = kept.rotations[: args.frames].astype(np.float32)
    positions = kept.positions[: args.frames].astype(np.float32)
    old, new = [], []
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(args.rounds):
            old.append(per_frame(Path(folder) / "old.bvh", kept.skeleton, take.skeleton, rotations, positions))
            new.append(block(Path(folder) / "new.bvh", kept.skeleton, take.skeleton, rotations, positions))
    print(
        f"{kept.skeleton.num_joints} joints kept, {take.skeleton.num_joints} written, {len(rotations)} frames, "
        f"{args.rounds} rounds alternating; load average {os.getloadavg()[0]:.2f}"
    )
    print(f"per-frame path  ms per frame median {1000 * np.median(old):.3f}  (min {1000 * min(old):.3f})")
    print(f"block recorder  ms per frame median {1000 * np.median(new):.3f}  (min {1000 * min(new):.3f})")


if __name__ == "__main__":
    main()
