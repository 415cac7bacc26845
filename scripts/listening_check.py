"""Measure the listening state on the shipped model and print the figures: the head's speed relative to the chest in
a long silence with listening on and off (the frozen model output), when the state is entered and how soon it is
left once speech comes back.

The signal: a real ARCTIC sentence, SILENCE_S of digital silence, the sentence again; it is pushed through a
`StreamingGenerator` one hop at a time, so every frame's state is read.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.features.silence import SPEECH_DBFS
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.stream.live.streaming_generator import Pose, StreamingGenerator

SR = 16000
SILENCE_S = 8.0
#: Samples pushed at a time: under the smallest gap between two pose frames' last samples, so one frame per push.
HOP = 200
SPEECH = Path(__file__).resolve().parents[1] / "tests" / "data" / "speech" / "arctic_a0007.wav"


@dataclass
class Run:
    """The frames of one run and each frame's listening state and blend weight."""

    poses: list[Pose]
    listening: np.ndarray  # (K,) bool
    weights: np.ndarray  # (K,)


def signal(speech: np.ndarray, silence_s: float = SILENCE_S) -> tuple[np.ndarray, float, float]:
    """Speech, digital silence, speech; with the silence's start and end (s)."""
    gap = np.zeros(int(round(silence_s * SR)), dtype=speech.dtype)
    start = speech.shape[0] / SR
    return np.concatenate([speech, gap, speech]), start, start + silence_s


def run(model: PretrainedModel, audio: np.ndarray, listening: bool, seed: int = 0) -> Run:
    """Push `audio` HOP samples at a time; the poses and the state after each one."""
    generator = StreamingGenerator(model, next(iter(model.styles)), seed=seed, root_mode="locked", listening=listening)
    poses, states, weights = [], [], []
    for start in range(0, audio.shape[0], HOP):
        for pose in generator.push(audio[start : start + HOP]):
            poses.append(pose)
            states.append(generator.listening)
            weights.append(generator.listening_weight)
    return Run(poses, np.array(states), np.array(weights))


def head_speeds(model: PretrainedModel, poses: list[Pose]) -> np.ndarray:
    """Angular speed (degrees per second) of the head relative to the chest, per frame step."""
    head, chest = (model.skeleton.names.index(name) for name in ("Head", "Chest"))
    relative = np.stack([pose.world_matrices[chest].T @ pose.world_matrices[head] for pose in poses])
    steps = np.einsum("kji,kjl->kil", relative[:-1], relative[1:])
    cosines = np.clip((np.trace(steps, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return np.degrees(np.arccos(cosines)) * model.fps


def first_speech_after(poses: list[Pose], time_s: float) -> int:
    """Index of the first frame at or after `time_s` whose audio level is speech."""
    return next(k for k, pose in enumerate(poses) if pose.time >= time_s and pose.audio_level > SPEECH_DBFS)


def figures(model: PretrainedModel, speech: np.ndarray, seed: int = 0) -> dict[str, float]:
    """Entry time into the silence, exit delays, and the head's mean speed while listening, on and off."""
    audio, start, end = signal(speech)
    on, off = run(model, audio, True, seed), run(model, audio, False, seed)
    entered = int(np.argmax(on.listening))
    back = first_speech_after(on.poses, end)
    left = back + int(np.argmin(on.listening[back:]))
    faded = back + int(np.argmax(on.weights[back:] == 0.0))
    window = slice(entered, back)  # the frames in the listening state
    fps = model.fps
    return {
        "entry_s": on.poses[entered].time - start,
        "exit_frames": left - back,
        "weight_zero_frames": faded - back,
        "head_speed_on": float(head_speeds(model, on.poses)[window].mean()),
        "head_speed_off": float(head_speeds(model, off.poses)[window].mean()),
        "listening_s": (back - entered) / fps,
    }


def main() -> None:
    """Print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--wav", type=Path, default=SPEECH, help="the speech (default: ARCTIC a0007)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    model = PretrainedModel.load("default")
    f = figures(model, load_audio(args.wav), args.seed)
    print(f"speech, {SILENCE_S:g} s of digital silence, speech again ({args.wav.name}, seed {args.seed})")
    print(f"entered listening {f['entry_s']:.3f} s into the silence, listened {f['listening_s']:.2f} s")
    print(
        f"left listening {f['exit_frames']} frames after the first speech frame, "
        f"blend weight 0 after {f['weight_zero_frames']} frames ({f['weight_zero_frames'] / model.fps:.3f} s)"
    )
    print(
        f"head speed relative to the chest while listening: {f['head_speed_on']:.2f} deg/s with listening, "
        f"{f['head_speed_off']:.2f} deg/s without (the model's own output)"
    )


if __name__ == "__main__":
    main()
