"""Heading drift per root mode: streams N minutes of looped speech through `gesturecast stream`'s own path (a WAV
replayed as fast as possible, recorded as BVH), once per root mode, and prints how far the body turned.

Heading drift is `gesturecast.model.features.humanlike.heading_drift` of the recording (the yaw of the hips' body
frame, mean of the last second minus mean of the first); "farthest" is the largest distance of that yaw from its
first second's mean; the per-frame correction is how much a mode's root turned differently from the free root's in
one frame (the same audio gives every mode the same motion, so the free run is the reference).

    python scripts/heading_drift.py                      # the shipped model, the demo's speech, 10 minutes
    python scripts/heading_drift.py --minutes 2 --wav ../shared/data/zeggs/001_Neutral_0_x_1_0.wav
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gesturecast.model.features.humanlike import FPS, body_track, heading_drift
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.inference.pretrained import asset_path
from gesturecast.stream.live.root_modes import ROOT_MODES
from gesturecast.stream.live.session import SessionOptions, build_engine
from gesturecast.stream.wire.frame import Frame


class RootYaw:
    """A publisher that keeps the yaw (radians, about +y, unwrapped later) of every frame's root."""

    def __init__(self) -> None:
        self.yaws: list[float] = []

    def publish(self, frame: Frame) -> None:
        w, _, y, _ = frame.root_rotation.tolist()
        self.yaws.append(2.0 * math.atan2(y, w))

    def close(self) -> None:
        pass


@dataclass(frozen=True)
class ModeRun:
    """One root mode's stream: the recording's heading drift and farthest turn (degrees), the root's yaw per frame."""

    mode: str
    drift_deg: float
    farthest_deg: float
    root_yaw: np.ndarray  # (T,) radians, unwrapped
    wall_seconds: float


def stream_mode(model: str, wav: str, seconds: float, mode: str, record: Path) -> ModeRun:
    """`gesturecast stream --model M --wav W --loop --fast --duration S --record R --root MODE`, with a root probe."""
    options = SessionOptions(model=model, wav=wav, fast=True, loop=True, record=str(record), root=mode)
    engine, _ = build_engine(options, status=None, progress=False)
    probe = RootYaw()
    engine.publishers.append(probe)
    started = time.perf_counter()
    engine.run(duration=seconds)
    wall = time.perf_counter() - started
    motion = read_bvh(record)
    forward = body_track(motion, skip_s=0.0).body_axes[:, 2]
    heading = np.degrees(np.unwrap(np.arctan2(forward[:, 0], forward[:, 2])))
    farthest = float(np.abs(heading - heading[: int(FPS)].mean()).max())
    return ModeRun(mode, heading_drift(motion), farthest, np.unwrap(np.array(probe.yaws)), wall)


def largest_correction_deg(run: ModeRun, free: ModeRun) -> float:
    """The largest per-frame difference between this run's root turn and the free root's, in degrees."""
    frames = min(len(run.root_yaw), len(free.root_yaw))
    turned = np.diff(run.root_yaw[:frames]) - np.diff(free.root_yaw[:frames])
    return float(np.degrees(np.abs(turned).max())) if turned.size else 0.0


def main(argv: list[str] | None = None) -> int:
    """Command line: stream each mode, print one row per mode."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", default="default", help="checkpoint (default: the shipped model)")
    parser.add_argument("--wav", default=str(asset_path("demo_speech.wav")), help="speech to loop")
    parser.add_argument("--minutes", type=float, default=10.0, help="minutes of audio per root mode")
    parser.add_argument("--modes", nargs="+", default=list(ROOT_MODES), choices=ROOT_MODES)
    parser.add_argument("--keep", help="keep the recordings (MODE.bvh) in this folder")
    args = parser.parse_args(argv)
    from gesturecast.model.core.threads import set_threads

    set_threads(1)
    modes = ["free"] + [m for m in args.modes if m != "free"]  # the free run is every correction's reference
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(args.keep) if args.keep else Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        runs = {
            mode: stream_mode(args.model, args.wav, args.minutes * 60.0, mode, folder / f"{mode}.bvh") for mode in modes
        }
    print(
        f"{args.minutes:g} min of {Path(args.wav).name} looped, model {args.model}, {len(runs['free'].root_yaw)} frames"
    )
    print(f"{'root':<10}{'heading drift':>15}{'farthest':>11}{'largest per-frame correction':>30}{'wall':>8}")
    for mode in args.modes:
        run, correction = runs[mode], largest_correction_deg(runs[mode], runs["free"])
        row = f"{run.drift_deg:>13.2f} °{run.farthest_deg:>9.2f} °{correction:>28.4f} °{run.wall_seconds:>7.0f}s"
        print(f"{mode:<10}{row}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
