"""Real-data sanity figures for a model trained on the real ZEGGS take: joint-position error of
generation from the take's own speech and style against the take's motion, and how the generated
hand-speed histogram compares to the take's.

    python scripts/real_data_check.py --model RUN/model.pt --prepared DATA --wav TAKE.wav --bvh TAKE.bvh
"""

from __future__ import annotations

import argparse

import numpy as np

from gesturecast.model.core.threads import set_threads
from gesturecast.model.evaluation.metrics import (
    hellinger,
    joint_speed,
    position_error,
    root_space_positions,
    speed_histogram,
)
from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.features.loudness import normalize_loudness
from gesturecast.model.inference.generate import generate_features
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.training.dataset import PreparedData


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True)
    parser.add_argument("--prepared", required=True, help="the prepared take (for its kept segments and features)")
    parser.add_argument("--wav", required=True)
    parser.add_argument("--bvh", required=True, help="the take itself, used as the style exemplar")
    args = parser.parse_args()
    set_threads(1)
    model = PretrainedModel.load(args.model)
    take = PreparedData.load(args.prepared).takes[0]
    embedding = model.style_embedding(args.bvh)
    speech = normalize_loudness(load_audio(args.wav), 16000)
    generated = generate_features(model, speech, embedding, prior=model.choice_prior(args.bvh, embedding))
    frames = min(len(generated), len(take.motion))
    truth = take.motion[:frames].astype(np.float64)
    gen_pos = root_space_positions(generated[:frames], model.layout, model.skeleton, model.fps)
    true_pos = root_space_positions(truth, model.layout, model.skeleton, model.fps)
    mean_pose = np.broadcast_to(true_pos.mean(axis=0), true_pos.shape)
    hands = [model.skeleton.index(n) for n in ("LeftHand", "RightHand")]
    edges = np.linspace(0.0, 150.0, 31)
    speeds = {
        name: joint_speed(p[:, hands], model.fps).ravel() for name, p in (("take", true_pos), ("generated", gen_pos))
    }
    hist = {k: speed_histogram(v, edges) for k, v in speeds.items()}
    print(f"frames compared              {frames}")
    print(
        f"joint position error (cm)    {position_error(gen_pos, true_pos):.2f}   "
        f"(the take's own mean pose scores {position_error(mean_pose, true_pos):.2f})"
    )
    print(f"hand speed mean (cm/s)       take {speeds['take'].mean():.1f}   generated {speeds['generated'].mean():.1f}")
    print(
        f"hand speed p90 (cm/s)        take {np.percentile(speeds['take'], 90):.1f}   "
        f"generated {np.percentile(speeds['generated'], 90):.1f}"
    )
    distance = hellinger(hist["take"], hist["generated"])
    print(f"hand-speed histogram Hellinger distance (5 cm/s bins, 0-150)  {distance:.3f}")
    print(f"motion NaN-free              {bool(np.isfinite(generated).all())}")


if __name__ == "__main__":
    main()
