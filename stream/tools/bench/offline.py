"""Offline generation speed: seconds of audio turned into a Motion per second of compute."""

from __future__ import annotations

import time

from gesturecast.model.inference.generate import features_to_full_motion, generate_features
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.stream.tools.bench.inputs import synthetic_speech


def offline_throughput(model: PretrainedModel, seconds: float) -> dict[str, float]:
    """Offline generation (features, model, decoding to a Motion) on `seconds` of audio: audio s per compute s."""
    audio = synthetic_speech(seconds)
    embedding = model.style_embedding(next(iter(model.styles)))
    generate_features(model, audio[:16000], embedding)  # warm-up: first calls allocate and pick kernels
    start = time.perf_counter()
    features_to_full_motion(model, generate_features(model, audio, embedding))
    elapsed = time.perf_counter() - start
    return {"audio_s": seconds, "compute_s": elapsed, "x_real_time": seconds / elapsed}
