"""The torch fp32 backend's whole frame (features, step, decode, fill, OSC + VMC) with its step run by `PackedStep`
against the same inference copy stepped by its modules (`GestureModel.step` and `restyle`), alternating blocks of
frames in one process on the same audio, so both see the same machine; prints p50 / p99 per variant and of the
step alone.

    taskset -c 0 python scripts/torch_step_ab.py [--model default|paper|CHECKPOINT] [--frames 100 --rounds 12]

A config name (`paper`, `small`, a TOML) gets random weights, as `gesturecast bench` gives it.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gesturecast.model.core.threads import set_threads
from gesturecast.model.features.speech_features import SpeechFeatureConfig
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.inference.torch_step import TorchStepBackend
from gesturecast.model.nets.networks import GestureModel
from gesturecast.stream.live.batched import BatchedGenerator
from gesturecast.stream.live.engine import fill_many
from gesturecast.stream.live.streaming_generator import StreamingGenerator
from gesturecast.stream.tools.bench.inputs import checkpoint_for, frame_chunks, synthetic_speech
from gesturecast.stream.tools.bench.rig import FrameRig


class ModuleStep:
    """The step backend before PackedStep: the inference copy's own modules, on numpy arrays."""

    def __init__(self, model: GestureModel) -> None:
        self.model = model

    def init_state(self, batch: int, style_embedding: np.ndarray, y0: np.ndarray) -> Any:
        """GestureModel.init_state."""
        with torch.no_grad():
            return self.model.init_state(batch, torch.from_numpy(style_embedding), torch.from_numpy(y0))

    def restyle(self, state: Any, style_embedding: np.ndarray) -> Any:
        """GestureModel.restyle."""
        with torch.no_grad():
            return self.model.restyle(state, torch.from_numpy(np.asarray(style_embedding, np.float32)))

    def step(self, audio_frame: np.ndarray, state: Any) -> tuple[np.ndarray, Any]:
        """GestureModel.step."""
        with torch.no_grad():
            y, state = self.model.step(torch.from_numpy(np.asarray(audio_frame, np.float32)), state)
        return y.numpy(), state


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", default="default", help="a checkpoint, default, or a config (random weights)")
    parser.add_argument("--frames", type=int, default=100, help="frames per block")
    parser.add_argument("--rounds", type=int, default=12, help="blocks per variant (the first two warm up)")
    args = parser.parse_args()
    set_threads(1)
    with tempfile.TemporaryDirectory(prefix="gesturecast-ab-") as workdir:
        model = PretrainedModel.load(checkpoint_for(args.model, Path(workdir))[0])
    lean = TorchStepBackend(model.inference_model)
    backends = {"modules": ModuleStep(lean.model), "PackedStep": lean}
    cfg = SpeechFeatureConfig(fps=int(model.fps))
    chunks = frame_chunks(synthetic_speech(args.frames * args.rounds / model.fps + 1.0), args.frames * args.rounds, cfg)
    runs = {}
    for name, backend in backends.items():
        generator = StreamingGenerator(model, next(iter(model.styles)), root_mode="free", backend=backend)
        batch = BatchedGenerator(model, backend)
        batch.add("stream", generator)
        runs[name] = (batch, FrameRig(model, generator), [])
    for block in range(args.rounds):
        for batch, rig, times in runs.values():
            for chunk in chunks[block * args.frames : (block + 1) * args.frames]:
                start = time.perf_counter()
                batch.push_many({"stream": chunk})
                while batch.ready():
                    rig.send(fill_many([rig.engine], list(batch.step().values()))[0])
                if block >= 2:
                    times.append(time.perf_counter() - start)
                rig.sink.drain()
    for name, (batch, rig, times) in runs.items():
        frame = np.percentile(np.array(times) * 1e3, [50, 99])
        steps = np.percentile(np.array(list(batch.step_seconds)[-len(times) :]) * 1e3, [50, 99])  # the last 1024 kept
        print(
            f"{name:>10}: whole frame p50 {frame[0]:.3f} p99 {frame[1]:.3f} ms; step + decode p50 {steps[0]:.3f} "
            f"p99 {steps[1]:.3f} ms ({len(times)} frames)"
        )
        rig.close()


if __name__ == "__main__":
    main()
