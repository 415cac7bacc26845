"""Measure the procedural fingers on the shipped model and print the figures: each hand's index and little proximal
flexion range over a WAV, how much of it the hands present, beat and point, the largest frame-to-frame change of
any finger angle, the wrists' follow-through (model/features/wrist_lag.py: the lag it adds to each hand, per frame),
and the per-frame cost of `LiveHands.fill`.

The WAV is pushed through a `StreamingGenerator` in 0.1 s blocks as a live source delivers it; the hands read the
poses' world positions in metres, as the engine gives them.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.features.wrist_lag import WristLag
from gesturecast.model.geometry.units import metres_per_unit
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.stream.live.hands import LiveHands
from gesturecast.stream.live.session import pick_skeleton_map
from gesturecast.stream.live.streaming_generator import StreamingGenerator

BLOCK = 1600
SPEECH = Path(__file__).resolve().parents[1] / "tests" / "data" / "speech" / "arctic_a0007.wav"
TIMING_PASSES = 20


def main() -> None:
    """Print the figures for one WAV and seed."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--wav", default=str(SPEECH))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    model = PretrainedModel.load("default")
    scale = metres_per_unit(model.skeleton.units)
    speech = load_audio(args.wav)
    generator = StreamingGenerator(model, next(iter(model.styles)), seed=args.seed)
    positions, lags = [], []
    wrists = WristLag(model.layout, model.skeleton, model.fps)  # replays the stream's follow-through to read it
    for start in range(0, speech.shape[0], BLOCK):
        for pose in generator.push(speech[start : start + BLOCK]):
            positions.append(pose.world_positions * scale)
            wrists.apply(pose.features.copy())
            lags.append(wrists.lag_degrees)
    hands = LiveHands.for_retargeter(pick_skeleton_map(model, None), model.fps, seed=args.seed)
    out = np.zeros((30, 4))
    angles, weights, pointing = [], [], []
    for world in positions:
        hands.fill(world, out)
        angles.append(hands.angles)
        weights.append(hands.weights.copy())
        pointing.append(list(hands.pointing))
    angles, weights, pointing = np.array(angles), np.array(weights), np.array(pointing)
    print(f"{len(positions)} frames of {args.wav}, seed {args.seed}")
    for hand, side in enumerate(("left", "right")):
        index, little = angles[:, hand, 1, 0], angles[:, hand, 4, 0]
        print(
            f"{side:5}: index proximal flexion {index.min():.1f} to {index.max():.1f} deg, little proximal "
            f"{little.min():.1f} to {little.max():.1f} deg; presenting mean {weights[:, hand, 0].mean():.2f}, "
            f"beat mean {weights[:, hand, 1].mean():.2f}, pointing {pointing[:, hand].sum()} frames"
        )
    print(f"largest frame-to-frame change of a finger angle: {np.abs(np.diff(angles, axis=0)).max():.2f} deg")
    lag = np.array(lags)
    print(
        "wrist follow-through (both hands): median {:.1f}, p95 {:.1f}, largest {:.1f} deg".format(
            *np.percentile(lag, [50, 95, 100])
        )
    )
    started = time.perf_counter()
    for _ in range(TIMING_PASSES):
        for world in positions:
            hands.fill(world, out)
    cost = (time.perf_counter() - started) / (TIMING_PASSES * len(positions))
    print(f"LiveHands.fill: {cost * 1e6:.0f} us per frame (one thread)")


if __name__ == "__main__":
    main()
