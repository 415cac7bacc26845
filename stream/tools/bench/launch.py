"""Launch to first pose: a fresh Python process that loads the model, builds the stream and pushes audio until
the first pose, timed from the parent's spawn, with its resident memory then."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.core.threads import set_threads
from gesturecast.model.inference.backends import make_step_backend
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.stream.live.streaming_generator import StreamingGenerator
from gesturecast.stream.tools.bench.inputs import synthetic_speech
from gesturecast.stream.tools.bench.machine import rss_mb


def first_pose_child(checkpoint: str, backend: str, precision: str, launched: float) -> None:
    """Run in a fresh interpreter: load, build the stream, push audio until the first pose; print JSON
    with the wall time since `launched` (time.time() of the parent just before spawning) and the RSS."""
    set_threads(1)
    loaded = time.time()
    model = PretrainedModel.load(checkpoint)
    step = make_step_backend(model, backend, precision)
    generator = StreamingGenerator(model, next(iter(model.styles)), backend=step)
    ready = time.time()
    audio = synthetic_speech(1.0)
    chunk = 16000 // int(model.fps)
    offset = 0
    while not generator.push(audio[offset : offset + chunk]):
        offset += chunk
    done = time.time()
    print(
        json.dumps(
            {"first_pose_s": done - launched, "imports_s": loaded - launched, "setup_s": ready - loaded, **rss_mb()}
        )
    )


def first_pose(checkpoint: Path, backend: str, precision: str) -> dict[str, float]:
    """Launch a fresh Python process that streams: time to its first pose and its RSS then."""
    code = (
        "import sys; from gesturecast.stream.tools.bench.launch import first_pose_child; "
        "first_pose_child(sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4]))"
    )
    launched = time.time()
    result = subprocess.run(
        [sys.executable, "-c", code, str(checkpoint), backend, precision, repr(launched)],
        capture_output=True,
        text=True,
        env=dict(os.environ, OMP_NUM_THREADS="1"),
    )
    if result.returncode != 0:
        raise GesturecastError(f"first-pose run failed: {result.stderr.strip().splitlines()[-1:]}")
    return json.loads(result.stdout.strip().splitlines()[-1])
