"""What one frame costs on one step backend: each part of the frame stepped one by one (audio features, speech
encoder, generator, decoding, retargeting, publishing), and the whole frame through the real streaming path."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from gesturecast.model.features.speech_features import SpeechFeatureConfig, StreamingSpeechFeatures
from gesturecast.model.inference.backends import StepBackend
from gesturecast.model.inference.numpy_step import NumpyStepModel
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.inference.torch_step import TorchStepBackend
from gesturecast.stream.live.batched import BatchedGenerator
from gesturecast.stream.live.engine import fill_many
from gesturecast.stream.live.streaming_generator import StreamingGenerator
from gesturecast.stream.tools.bench.inputs import frame_chunks, synthetic_speech
from gesturecast.stream.tools.bench.rig import FrameRig
from gesturecast.stream.tools.bench.settings import BenchSettings
from gesturecast.stream.tools.bench.timing import FRAME_BUDGET_MS, percentiles

COMPONENTS = ("audio_features", "speech_encoder", "generator", "model_step", "decode", "face", "retarget", "publish")


def _clock(timings: dict[str, list[float]], name: str, start: float) -> float:
    """Append the time since `start` to timings[name]; returns now."""
    now = time.perf_counter()
    timings[name].append(now - start)
    return now


def component_costs(
    model: PretrainedModel, backend: StepBackend, chunks: list[np.ndarray], warmup: int, rig: FrameRig
) -> dict[str, dict[str, float] | None]:
    """p50/p99 of each part of the frame, stepping the parts one by one on the same audio."""
    speech = StreamingSpeechFeatures(SpeechFeatureConfig(fps=int(model.fps)))
    embedding = model.style_embedding(next(iter(model.styles)))
    state = backend.init_state(1, embedding, model.initial_pose())
    decoder = StreamingGenerator(model, next(iter(model.styles)), root_mode="free", backend=backend)
    timings: dict[str, list[float]] = {name: [] for name in COMPONENTS}
    for index, chunk in enumerate(chunks):
        start = time.perf_counter()
        feats = model.audio_features(speech.push(chunk))
        now = _clock(timings, "audio_features", start)
        step_start = now
        if isinstance(backend, TorchStepBackend) and backend.lean_step is not None:  # torch fp32: its two halves
            with torch.no_grad():
                embedded = backend.lean_step.speech(torch.from_numpy(feats), state)
                now = _clock(timings, "speech_encoder", now)
                y = backend.lean_step.generator(embedded, state.generator).numpy()
                now = _clock(timings, "generator", now)
        elif isinstance(backend, NumpyStepModel):  # the int8 step too
            embedded = backend.speech_step(feats, state)
            now = _clock(timings, "speech_encoder", now)
            y = backend.generator_step(embedded, state.generator)
            now = _clock(timings, "generator", now)
        else:
            y, _ = backend.step(feats, state)
        now = _clock(timings, "model_step", step_start)
        pose = decoder.decode(index, y[0], 0.0)
        now = _clock(timings, "decode", now)
        if rig.engine.face is not None:  # the face of this frame; fill below then only copies it
            rig.engine.face.hear(chunk)
            rig.engine.face.fill(pose.index, rig.engine.frame.face)
        now = _clock(timings, "face", now)
        frame = rig.engine.fill(pose)
        now = _clock(timings, "retarget", now)
        for publisher in rig.publishers:
            publisher.publish(frame)
        _clock(timings, "publish", now)
        rig.sink.drain()
    if not rig.retargets:
        timings["retarget"] = []
    if rig.engine.face is None:
        timings["face"] = []
    return {name: percentiles(values[warmup:]) if values[warmup:] else None for name, values in timings.items()}


def whole_frame_costs(
    generator: StreamingGenerator, chunks: list[np.ndarray], warmup: int, rig: FrameRig
) -> dict[str, float]:
    """p50/p99 of the real path per frame, as `gesturecast stream` runs it: the generator as a batch of one
    (BatchedGenerator.push_many(one frame of audio), step) -> fill_many -> publish."""
    batch = BatchedGenerator(generator.model, generator.backend)
    batch.add("stream", generator)
    timings = []
    for chunk in chunks:
        start = time.perf_counter()
        batch.push_many({"stream": chunk})
        while batch.ready():
            rig.send(fill_many([rig.engine], list(batch.step().values()))[0])
        timings.append(time.perf_counter() - start)
        rig.sink.drain()
    return percentiles(timings[warmup:])


def frame_report(model: PretrainedModel, backend: StepBackend, settings: BenchSettings) -> dict[str, Any]:
    """Components, their p50 sum, the real whole frame and its real-time factor for one step backend."""
    cfg = SpeechFeatureConfig(fps=int(model.fps))
    count = settings.warmup + settings.frames
    chunks = frame_chunks(synthetic_speech(count / model.fps + 1.0), count, cfg)
    generator = StreamingGenerator(model, next(iter(model.styles)), root_mode="free", backend=backend)
    rig = FrameRig(model, generator)
    try:
        components = component_costs(model, backend, chunks, settings.warmup, rig)
        total = whole_frame_costs(generator, chunks, settings.warmup, rig)
    finally:
        rig.close()
    parts = ("audio_features", "model_step", "decode", "face", "retarget", "publish")
    return {
        "components": components,
        "component_sum_p50_ms": sum(components[p]["p50_ms"] for p in parts if components[p] is not None),
        "frame": total,
        "real_time_factor": total["p50_ms"] / FRAME_BUDGET_MS,
    }


def per_stream_p50_ms(
    frame: dict[str, Any], parts: tuple[str, ...] = ("audio_features", "decode", "face", "retarget", "publish")
) -> float:
    """The per-stream (not batched) part of a frame: by default audio features, decode, face, retarget, publish
    (p50)."""
    return sum(frame["components"][p]["p50_ms"] for p in parts if frame["components"][p] is not None)
