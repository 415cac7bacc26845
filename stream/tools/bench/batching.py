"""Many streams at once: batched model steps and batched decoding for B streams, whole frames of B avatars in one
process (the path of `stream --avatars`), and how many streams fit in a 30 fps frame."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from gesturecast.model.features.speech_features import SpeechFeatureConfig
from gesturecast.model.inference.backends import StepBackend
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.stream.live.batched import BatchedGenerator
from gesturecast.stream.live.engine import fill_many
from gesturecast.stream.live.session import pick_skeleton_map
from gesturecast.stream.live.streaming_generator import StreamingGenerator, decode_streams
from gesturecast.stream.tools.bench.inputs import frame_chunks, synthetic_speech
from gesturecast.stream.tools.bench.rig import FrameRig, UdpSink
from gesturecast.stream.tools.bench.settings import BenchSettings
from gesturecast.stream.tools.bench.timing import FRAME_BUDGET_MS, percentiles

#: The batch sizes measured, with 24 and 32 (the fp32 and int8 streams targets) and 100 (the default model's).
BATCHES = (1, 2, 4, 8, 16, 24, 32, 48, 64, 100, 128)


def batched_costs(model: PretrainedModel, backend: StepBackend, settings: BenchSettings) -> dict[str, Any]:
    """p50/p99 of one batched model step (speech encoder + generator) for each B in BATCHES."""
    embedding = model.style_embedding(next(iter(model.styles)))
    rng = np.random.default_rng(0)
    out: dict[str, Any] = {}
    for batch in BATCHES:
        state = backend.init_state(batch, embedding, model.initial_pose())
        frames = rng.standard_normal((64, batch, model.numpy_model.in_dim)).astype(np.float32)
        for i in range(3):
            backend.step(frames[i], state)
        timings: list[float] = []
        deadline = time.perf_counter() + settings.batch_seconds
        while len(timings) < settings.batch_min_iterations or time.perf_counter() < deadline:
            start = time.perf_counter()
            backend.step(frames[len(timings) % 64], state)
            timings.append(time.perf_counter() - start)
        out[str(batch)] = percentiles(timings)
    return out


def batched_decode_costs(model: PretrainedModel, settings: BenchSettings) -> dict[str, Any]:
    """p50/p99 of decoding one frame of B streams at once (`decode_streams`, as the batched runner does:
    denormalise, each stream's root, local transforms and FK for all B in one batch)."""
    rng = np.random.default_rng(0)
    out: dict[str, Any] = {}
    style = next(iter(model.styles))
    for batch in BATCHES:
        generators = [StreamingGenerator(model, style, root_mode="free") for _ in range(batch)]
        outputs = rng.standard_normal((8, batch, model.layout.dim)).astype(np.float32)
        timings: list[float] = []
        deadline = time.perf_counter() + settings.batch_seconds / 4
        while len(timings) < settings.batch_min_iterations or time.perf_counter() < deadline:
            index = len(timings)
            start = time.perf_counter()
            decode_streams(generators, [index] * batch, outputs[index % 8], [0.0] * batch)
            timings.append(time.perf_counter() - start)
        out[str(batch)] = percentiles(timings)
    return out


def avatar_frame_costs(model: PretrainedModel, backend: StepBackend, settings: BenchSettings) -> dict[str, Any]:
    """p50/p99 of one whole frame of B avatars in one process for each B in BATCHES, on the path `stream --avatars`
    runs: every avatar's audio features (`BatchedGenerator.push_many`, one frame of audio each), one batched step
    with batched decoding (`BatchedGenerator.step`), the avatars' retargeting in one call (`fill_many`), then every
    avatar's OSC + VMC sends (`FrameRig`)."""
    cfg = SpeechFeatureConfig(fps=int(model.fps))
    count = settings.avatar_warmup + settings.avatar_frames
    chunks = frame_chunks(synthetic_speech(count / model.fps + 1.0), count, cfg)
    style = next(iter(model.styles))
    sink = UdpSink()
    retargeter = pick_skeleton_map(model, None)
    out: dict[str, Any] = {}
    try:
        for batch in BATCHES:
            runner = BatchedGenerator(model, backend)
            rigs: dict[str, FrameRig] = {}
            for i in range(batch):
                lane = StreamingGenerator(model, style, root_mode="free")
                runner.add(f"avatar{i}", lane)
                rigs[f"avatar{i}"] = FrameRig(model, lane, sink, retargeter)
            timings = []
            for chunk in chunks:
                start = time.perf_counter()
                runner.push_many({name: chunk for name in runner.names})
                poses = runner.step()
                frames = fill_many([rigs[name].engine for name in poses], list(poses.values()))
                for name, frame in zip(poses, frames):
                    rigs[name].send(frame)
                timings.append(time.perf_counter() - start)
                sink.drain()
            for rig in rigs.values():
                rig.close()
            out[str(batch)] = percentiles(timings[settings.avatar_warmup :])
    finally:
        sink.close()
    return out


def streams_at_30fps(batched: dict[str, Any], per_stream_ms: float = 0.0, shared: dict[str, Any] | None = None) -> int:
    """Largest measured B whose batched step p99, plus B x the per-stream work (p50) and the p50 of any
    `shared` batched work, stays within 1/30 s (0: none)."""

    def cost(b: str) -> float:
        return batched[b]["p99_ms"] + int(b) * per_stream_ms + (shared[b]["p50_ms"] if shared else 0.0)

    return max((int(b) for b in batched if cost(b) < FRAME_BUDGET_MS), default=0)
