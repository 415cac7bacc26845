"""The benchmark behind `gesturecast bench`: what one streaming frame costs, part by part, on one thread.

Per frame (numpy fp32, torch fp32 and int8, onnxruntime fp32 step backends): audio features, speech-encoder
step, generator step, decoding (features -> joints, FK), retargeting and publishing (raw OSC + VMC encoded and
sent to a local UDP socket), each p50/p99, plus the whole frame through the real StreamingGenerator/Engine
path; batched model steps for B streams; whole frames of B avatars in one process (the path of
`stream --avatars`, which the streams targets count); launch-to-first-pose and RSS of a fresh process; offline
generation throughput. A config name (small, paper, a TOML) gets random weights on the procedural
humanoid skeleton: costs do not depend on the weights' values, and the output says they are random.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from gesturecast.model.nets.checkpoint import save_checkpoint
from gesturecast.model.nets.config import load_config
from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.training.generate import features_to_full_motion, generate_features
from gesturecast.model.geometry.humanoid import humanoid_skeleton
from gesturecast.model.features.motion_features import Normalizer, motion_to_features
from gesturecast.model.nets.networks import GestureModel, parameter_counts
from gesturecast.model.inference.numpy_step import NumpyStepModel
from gesturecast.model.inference.pretrained import DEFAULT_MODEL, PretrainedModel, default_model_path
from gesturecast.model.geometry.skeleton import Motion
from gesturecast.model.features.speech_features import SpeechFeatureConfig, StreamingSpeechFeatures, samples_needed
from gesturecast.model.core.threads import set_threads
from gesturecast.stream.live.batched import BatchedGenerator
from gesturecast.stream.live.engine import Engine, fill_many
from gesturecast.stream.wire.frame import Frame
from gesturecast.stream.live.generator import Pose, StepBackend, StreamingGenerator, decode_streams, make_step_backend
from gesturecast.stream.wire.osc_publisher import OscPublisher
from gesturecast.stream.live.retarget import Retargeter
from gesturecast.stream.live.session import pick_skeleton_map, stream_info
from gesturecast.stream.live.sources import NoAudio
from gesturecast.stream.wire.vmc_publisher import VmcPublisher

#: The step variants measured: name -> (backend, precision). "numpy" is the default fp32 path, "fp32" torch's.
VARIANTS = {"numpy": ("numpy", "fp32"), "fp32": ("torch", "fp32"), "int8": ("torch", "int8"), "onnx": ("onnx", "fp32")}
BATCHES = (1, 2, 4, 8, 16, 24, 32, 48, 64, 100, 128)  # the sizes plus 24 (the fp32 target) and 100 (the default model's)
COMPONENTS = ("audio_features", "speech_encoder", "generator", "model_step", "decode", "retarget", "publish")
FRAME_BUDGET_MS = 1000.0 / 30.0
RANDOM_STYLE = "random"
#: The issue's acceptance figures (one thread): for the paper size, and for the shipped default model. The fp32
#: ones are checked for each fp32 backend that ran (suffix _numpy, none for torch, _onnx).
TARGETS = {"generator_p50_ms_fp32": 3.0, "generator_p50_ms_int8": 1.2, "frame_p99_ms_fp32": 6.0,
           "streams_int8": 32, "streams_fp32": 24, "offline_x_real_time": 10.0}
DEFAULT_TARGETS = {"frame_p99_ms_fp32": 2.0, "streams_best": 100}
#: Variants whose whole frame the fp32 frame target applies to, and the suffix of their check.
FP32_FRAME_CHECKS = {"numpy": "_numpy", "fp32": "", "onnx": "_onnx"}
HIGHER_IS_BETTER = {"streams_int8", "streams_fp32", "streams_best", "offline_x_real_time"}
#: The step backends `gesturecast stream --avatars` can batch (BatchedGenerator): the onnx figures are the
#: batched step alone, for comparison, and do not count towards the streams targets.
AVATAR_BACKENDS = ("numpy", "fp32", "int8")


@dataclasses.dataclass(frozen=True)
class BenchSettings:
    """How long to measure: per-frame iterations, warm-up frames, seconds per batch size, offline audio."""

    frames: int = 600
    warmup: int = 60
    batch_seconds: float = 1.5
    batch_min_iterations: int = 20
    offline_seconds: float = 20.0
    avatar_frames: int = 300  # 10 s of frames per batch size: p99 is then the 3rd-worst frame, not the worst
    avatar_warmup: int = 10
    quick: bool = False

    @classmethod
    def quick_settings(cls) -> BenchSettings:
        """A smoke-test run: every figure, few iterations (not for reporting)."""
        return cls(frames=30, warmup=5, batch_seconds=0.05, batch_min_iterations=3, offline_seconds=2.0,
                   avatar_frames=4, avatar_warmup=2, quick=True)


def percentiles(seconds: list[float] | np.ndarray) -> dict[str, float]:
    """p50, p99 and the minimum (the cost when nothing else ran: a floor on a loaded machine) in
    milliseconds of timing samples given in seconds, and their count."""
    values = np.asarray(seconds, dtype=np.float64) * 1000.0
    p50, p99 = np.percentile(values, [50, 99])
    return {"p50_ms": float(p50), "p99_ms": float(p99), "min_ms": float(values.min()), "n": int(values.size)}


def synthetic_speech(seconds: float, sr: int = 16000, seed: int = 0) -> np.ndarray:
    """Speech-like test audio: a 110-140 Hz harmonic voice plus noise, syllables at ≈4 Hz, short pauses."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * sr)) / sr
    pitch = 125.0 + 15.0 * np.sin(2 * np.pi * 0.3 * t)
    phase = 2 * np.pi * np.cumsum(pitch) / sr
    voice = sum(np.sin(k * phase) / k for k in range(1, 8))
    envelope = np.clip(np.sin(2 * np.pi * 4.0 * t), 0.0, None) * (np.sin(2 * np.pi * 0.25 * t) > -0.7)
    return (0.1 * envelope * (voice + 0.3 * rng.standard_normal(t.shape))).astype(np.float64)


def random_checkpoint_content(config: str, seed: int = 0) -> dict[str, Any]:
    """A loadable checkpoint of `config` (small, paper or a TOML) with random weights on the humanoid
    skeleton; motion statistics centred on its rest pose, so decoded poses stay plausible."""
    cfg = load_config(config)
    skeleton = humanoid_skeleton()
    rest = Motion(skeleton, np.tile([1.0, 0.0, 0.0, 0.0], (2, skeleton.num_joints, 1)),
                  np.broadcast_to(skeleton.offsets, (2, skeleton.num_joints, 3)).copy(), float(cfg.data.fps))
    features, layout = motion_to_features(rest, None)
    torch.manual_seed(seed)
    model = GestureModel(cfg, layout.dim)
    latent = cfg.style_encoder.latent_dim
    return {"config": cfg.to_dict(), "pose_dim": layout.dim, "state_dict": model.state_dict(),
            "normalizers": {"audio": Normalizer(np.full(81, -6.0), np.full(81, 2.0)).to_dict(),
                            "motion": Normalizer(features[0], np.full(layout.dim, 0.1)).to_dict()},
            "skeleton": skeleton.to_dict(),
            "data": {"full_skeleton": skeleton.to_dict(), "layout": layout.to_dict(), "fps": float(cfg.data.fps)},
            "styles": {RANDOM_STYLE: {"mu": [0.0] * latent, "logvar": [0.0] * latent}}}


def is_checkpoint(spec: str) -> bool:
    """Whether `--config` names a checkpoint file rather than a model config."""
    return spec.endswith(".pt") or (Path(spec).is_file() and not spec.endswith(".toml"))


def checkpoint_for(spec: str, workdir: Path) -> tuple[Path, bool]:
    """(checkpoint path, random weights?) for a checkpoint, "default" (the shipped model when this build
    has it), or a config name/TOML (random weights, written into workdir)."""
    if spec == DEFAULT_MODEL and default_model_path().is_file():
        return default_model_path(), False
    if is_checkpoint(spec):
        return Path(spec), False
    path = workdir / "random.pt"
    save_checkpoint(path, random_checkpoint_content(spec))
    return path, True


class UdpSink:
    """A local UDP socket the publishers send to; drained between frames, outside the timings."""

    def __init__(self) -> None:
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind(("127.0.0.1", 0))
        self.socket.setblocking(False)
        self.port = int(self.socket.getsockname()[1])

    def drain(self) -> int:
        """Read and drop every datagram waiting; returns how many there were."""
        count = 0
        while True:
            try:
                self.socket.recv(65536)
            except BlockingIOError:
                return count
            count += 1

    def close(self) -> None:
        """Close the socket."""
        self.socket.close()


def frame_chunks(audio: np.ndarray, frames: int, cfg: SpeechFeatureConfig) -> list[np.ndarray]:
    """Audio cut so that chunk k completes exactly pose frame k (as a live source delivers it)."""
    ends = samples_needed(np.arange(frames), cfg)
    starts = np.concatenate([[0], ends[:-1]])
    return [audio[a:b] for a, b in zip(starts, ends)]


class FrameRig:
    """What one frame passes through after the model: the engine's frame filling (retargeting) and
    the OSC and VMC publishers sending to a local UDP sink."""

    def __init__(self, model: PretrainedModel, generator: StreamingGenerator, sink: UdpSink | None = None,
                 retargeter: Retargeter | None = None) -> None:
        """`sink`: where to send (shared by many rigs; closed by its owner), or a new one owned by this rig;
        `retargeter`: one shared by many rigs (as `stream --avatars` shares one per model), else the model's own."""
        retargeter = pick_skeleton_map(model, None) if retargeter is None else retargeter
        info = stream_info(model, retargeter)
        self._owns_sink = sink is None
        self.sink = UdpSink() if sink is None else sink
        self.publishers: list[Any] = [OscPublisher("127.0.0.1", self.sink.port, info=info)]
        if retargeter is not None:
            self.publishers.append(VmcPublisher("127.0.0.1", self.sink.port, info=info))
        self.engine = Engine(NoAudio(), generator, info, [], retargeter, status=None)
        self.retargets = retargeter is not None

    def publish(self, pose: Pose) -> None:
        """Fill the frame and send it."""
        self.send(self.engine.fill(pose))

    def send(self, frame: Frame) -> None:
        """Send an already filled frame to every publisher."""
        for publisher in self.publishers:
            publisher.publish(frame)

    def close(self) -> None:
        """Close the publishers and the sink."""
        for publisher in self.publishers:
            publisher.close()
        if self._owns_sink:
            self.sink.close()


def _clock(timings: dict[str, list[float]], name: str, start: float) -> float:
    """Append the time since `start` to timings[name]; returns now."""
    now = time.perf_counter()
    timings[name].append(now - start)
    return now


def component_costs(model: PretrainedModel, backend: StepBackend, chunks: list[np.ndarray], warmup: int,
                    rig: FrameRig) -> dict[str, dict[str, float] | None]:
    """p50/p99 of each part of the frame, stepping the parts one by one on the same audio."""
    speech = StreamingSpeechFeatures(SpeechFeatureConfig(fps=int(model.fps)))
    embedding = model.style_embedding(next(iter(model.styles)))
    state = backend.init_state(1, embedding, model.initial_pose())
    split = isinstance(backend, GestureModel)
    numpy_split = isinstance(backend, NumpyStepModel)
    decoder = StreamingGenerator(model, next(iter(model.styles)), root_mode="free", backend=backend)
    timings: dict[str, list[float]] = {name: [] for name in COMPONENTS}
    with torch.no_grad():
        for index, chunk in enumerate(chunks):
            start = time.perf_counter()
            feats = model.audio_features(speech.push(chunk))
            now = _clock(timings, "audio_features", start)
            step_start = now
            if split:
                embedded, _ = backend.speech_encoder.step(feats, state.speech)
                now = _clock(timings, "speech_encoder", now)
                y, _ = backend.generator.step(embedded, state.generator)
                now = _clock(timings, "generator", now)
            elif numpy_split:
                embedded = backend.speech_step(feats.numpy(), state)
                now = _clock(timings, "speech_encoder", now)
                y = torch.from_numpy(backend.generator_step(embedded, state.generator))
                now = _clock(timings, "generator", now)
            else:
                y, _ = backend.step(feats, state)
            now = _clock(timings, "model_step", step_start)
            pose = decoder.decode(index, y[0], 0.0)
            now = _clock(timings, "decode", now)
            frame = rig.engine.fill(pose)
            now = _clock(timings, "retarget", now)
            for publisher in rig.publishers:
                publisher.publish(frame)
            _clock(timings, "publish", now)
            rig.sink.drain()
    if not rig.retargets:
        timings["retarget"] = []
    return {name: percentiles(values[warmup:]) if values[warmup:] else None for name, values in timings.items()}


def whole_frame_costs(generator: StreamingGenerator, chunks: list[np.ndarray], warmup: int,
                      rig: FrameRig) -> dict[str, float]:
    """p50/p99 of the real path per frame: StreamingGenerator.push(one frame of audio) -> fill -> publish."""
    timings = []
    for chunk in chunks:
        start = time.perf_counter()
        for pose in generator.push(chunk):
            rig.publish(pose)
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
    parts = ("audio_features", "model_step", "decode", "retarget", "publish")
    return {"components": components,
            "component_sum_p50_ms": sum(components[p]["p50_ms"] for p in parts if components[p] is not None),
            "frame": total, "real_time_factor": total["p50_ms"] / FRAME_BUDGET_MS}


def per_stream_p50_ms(frame: dict[str, Any], parts: tuple[str, ...] = ("audio_features", "decode", "retarget",
                                                                          "publish")) -> float:
    """The per-stream (not batched) part of a frame: by default audio features, decode, retarget, publish (p50)."""
    return sum(frame["components"][p]["p50_ms"] for p in parts if frame["components"][p] is not None)


def batched_costs(model: PretrainedModel, backend: StepBackend, settings: BenchSettings) -> dict[str, Any]:
    """p50/p99 of one batched model step (speech encoder + generator) for each B in BATCHES."""
    embedding = model.style_embedding(next(iter(model.styles)))
    generator = torch.Generator().manual_seed(0)
    out: dict[str, Any] = {}
    with torch.no_grad():
        for batch in BATCHES:
            state = backend.init_state(batch, embedding, model.initial_pose())
            frames = torch.randn(64, batch, model.model.speech_encoder.in_dim, generator=generator)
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
        outputs = torch.from_numpy(rng.standard_normal((8, batch, model.layout.dim)).astype(np.float32))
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
            with torch.no_grad():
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
            out[str(batch)] = percentiles(timings[settings.avatar_warmup:])
    finally:
        sink.close()
    return out


def streams_at_30fps(batched: dict[str, Any], per_stream_ms: float = 0.0,
                     shared: dict[str, Any] | None = None) -> int:
    """Largest measured B whose batched step p99, plus B x the per-stream work (p50) and the p50 of any
    `shared` batched work, stays within 1/30 s (0: none)."""
    def cost(b: str) -> float:
        return batched[b]["p99_ms"] + int(b) * per_stream_ms + (shared[b]["p50_ms"] if shared else 0.0)
    return max((int(b) for b in batched if cost(b) < FRAME_BUDGET_MS), default=0)


def offline_throughput(model: PretrainedModel, seconds: float) -> dict[str, float]:
    """Offline generation (features, model, decoding to a Motion) on `seconds` of audio: audio s per compute s."""
    audio = synthetic_speech(seconds)
    embedding = model.style_embedding(next(iter(model.styles)))
    generate_features(model, audio[:16000], embedding)  # warm-up: first calls allocate and pick kernels
    start = time.perf_counter()
    features_to_full_motion(model, generate_features(model, audio, embedding))
    elapsed = time.perf_counter() - start
    return {"audio_s": seconds, "compute_s": elapsed, "x_real_time": seconds / elapsed}


def _rss_mb() -> dict[str, float]:
    """Current and peak resident set size of this process (MB)."""
    fields = {}
    status = Path("/proc/self/status")
    if status.is_file():
        for line in status.read_text().splitlines():
            key, _, value = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                fields[key] = float(value.split()[0]) / 1024.0
    if not fields:
        import resource

        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        fields = {"VmRSS": peak, "VmHWM": peak}
    return {"rss_mb": fields["VmRSS"], "peak_rss_mb": fields["VmHWM"]}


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
    print(json.dumps({"first_pose_s": done - launched, "imports_s": loaded - launched, "setup_s": ready - loaded,
                      **_rss_mb()}))


def first_pose(checkpoint: Path, backend: str, precision: str) -> dict[str, float]:
    """Launch a fresh Python process that streams: time to its first pose and its RSS then."""
    code = ("import sys; from gesturecast.stream.tools.bench import first_pose_child; "
            "first_pose_child(sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4]))")
    launched = time.time()
    result = subprocess.run([sys.executable, "-c", code, str(checkpoint), backend, precision, repr(launched)],
                            capture_output=True, text=True, env=dict(os.environ, OMP_NUM_THREADS="1"))
    if result.returncode != 0:
        raise GesturecastError(f"first-pose run failed: {result.stderr.strip().splitlines()[-1:]}")
    return json.loads(result.stdout.strip().splitlines()[-1])


def read_bandwidth_gb_s(megabytes: int = 128, repeats: int = 7) -> float:
    """Single-thread memory read bandwidth now (median of summing a float32 array far larger than the L3):
    what bounds a batch-1 step, which reads every weight once per frame (DESIGN §7)."""
    data = np.ones(megabytes * 2**20 // 4, dtype=np.float32)
    timings = []
    for _ in range(repeats):
        start = time.perf_counter()
        data.sum()
        timings.append(time.perf_counter() - start)
    return data.nbytes / float(np.median(timings)) / 1e9


def _cpu_name() -> str:
    """The CPU model as the OS names it."""
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                return line.partition(":")[2].strip()
    return platform.processor() or platform.machine()


def _versions() -> dict[str, str]:
    """Versions of the libraries that set the figures."""
    versions = {"python": platform.python_version(), "torch": torch.__version__, "numpy": np.__version__}
    try:
        import onnxruntime

        versions["onnxruntime"] = onnxruntime.__version__
    except ImportError:
        versions["onnxruntime"] = "absent"
    return versions


def model_summary(spec: str, model: PretrainedModel, random_weights: bool) -> dict[str, Any]:
    """What was measured."""
    generator_bytes = sum(p.numel() * p.element_size() for p in model.model.generator.parameters())
    return {"spec": spec, "config": model.config.name, "weights": "random (untrained)" if random_weights else "checkpoint",
            "checkpoint": None if random_weights else str(model.path), "joints": model.skeleton.num_joints,
            "pose_dim": model.layout.dim, "gru_size": model.model.generator.gru_size,
            "parameters": parameter_counts(model.model), "generator_fp32_mb": generator_bytes / 1e6}


def target_checks(report: dict[str, Any]) -> dict[str, Any]:
    """The issue's acceptance figures next to the measured ones: the default model's for the default
    config, else the paper size's (which apply only to a paper-size run). The fp32 targets are checked for every
    fp32 backend that ran (numpy, torch, onnxruntime; the generator split exists for numpy and torch)."""
    frame, offline = report["frame"], report["offline"]
    streams = {name: a["streams_at_30fps"] for name, a in report["avatars"].items()}
    frames = {f"frame_p99_ms_fp32{suffix}": frame[name]["frame"]["p99_ms"]
              for name, suffix in FP32_FRAME_CHECKS.items() if name in frame}
    if report["model"]["config"] == "default":
        stated_for, targets = "default", DEFAULT_TARGETS
        measured = {**frames, "streams_best": max(streams.values())}
    else:
        stated_for, targets = "paper", TARGETS
        generators = {f"generator_p50_ms_fp32{FP32_FRAME_CHECKS[name]}": frame[name]["components"]["generator"]["p50_ms"]
                      for name in ("numpy", "fp32") if name in frame}
        measured = {**generators, "generator_p50_ms_int8": frame["int8"]["components"]["generator"]["p50_ms"],
                    **frames, "streams_int8": streams["int8"],
                    **{f"streams_fp32{FP32_FRAME_CHECKS[name]}": streams[name] for name in ("numpy", "fp32")
                       if name in streams},
                    "offline_x_real_time": offline["fp32"]["x_real_time"]}
    checks = {}
    for name, value in measured.items():
        base = name.removesuffix("_numpy").removesuffix("_onnx")  # the target for every fp32 backend
        goal = targets[base]
        checks[name] = {"target": goal, "measured": value,
                        "met": value >= goal if base in HIGHER_IS_BETTER else value <= goal}
    return {"stated_for": stated_for, "applies": report["model"]["config"] == stated_for, "checks": checks}


def run_bench(spec: str, settings: BenchSettings, progress: Callable[[str], None] = lambda _: None) -> dict[str, Any]:
    """Measure everything for `spec` (small, paper, a config TOML or a checkpoint); returns the report."""
    set_threads(1)
    report: dict[str, Any] = {"load_average_start": list(os.getloadavg())}
    with tempfile.TemporaryDirectory(prefix="gesturecast-bench-") as workdir:
        checkpoint, random_weights = checkpoint_for(spec, Path(workdir))
        model = PretrainedModel.load(checkpoint)
        report["model"] = model_summary(spec, model, random_weights)
        bandwidth = read_bandwidth_gb_s()
        report["machine"] = {"cpu": _cpu_name(), "cores": os.cpu_count(), "intra_op_threads": torch.get_num_threads(),
                             "read_bandwidth_gb_s": bandwidth,
                             "generator_fp32_floor_ms": report["model"]["generator_fp32_mb"] / bandwidth, **_versions()}
        report["settings"] = dataclasses.asdict(settings)
        backends, report["skipped"] = {}, {}
        for name, (backend, precision) in VARIANTS.items():
            progress(f"preparing {name}")
            try:
                backends[name] = make_step_backend(model, backend, precision)
            except GesturecastError as exc:  # onnxruntime not installed: measure the rest
                report["skipped"][name] = str(exc)
        report["frame"], report["batched"] = {}, {}
        for name, backend in backends.items():
            progress(f"per-frame costs, {name}")
            report["frame"][name] = frame_report(model, backend, settings)
        progress("batched decoding")
        report["batched_decode"] = batched_decode_costs(model, settings)
        for name, backend in backends.items():
            progress(f"batched steps, {name}")
            batched = batched_costs(model, backend, settings)
            frame = report["frame"][name]
            unbatched = per_stream_p50_ms(frame, ("audio_features", "retarget", "publish"))
            report["batched"][name] = {
                "steps": batched, "streams_at_30fps": streams_at_30fps(batched),
                "per_stream_p50_ms": per_stream_p50_ms(frame),
                "streams_at_30fps_with_per_stream_work": streams_at_30fps(batched, per_stream_p50_ms(frame)),
                "streams_at_30fps_with_batched_decode": streams_at_30fps(batched, unbatched, report["batched_decode"])}
        report["avatars"] = {}
        for name in AVATAR_BACKENDS:
            if name in backends:
                progress(f"many avatars in one process, {name}")
                frames = avatar_frame_costs(model, backends[name], settings)
                report["avatars"][name] = {"frames": frames, "streams_at_30fps": streams_at_30fps(frames)}
        progress("offline generation")
        int8_model = dataclasses.replace(model, model=backends["int8"])
        report["offline"] = {"fp32": offline_throughput(model, settings.offline_seconds),
                             "int8": offline_throughput(int8_model, settings.offline_seconds)}
        report["launch"] = {}
        for name in backends:
            backend, precision = VARIANTS[name]
            progress(f"launch to first pose, {name}")
            report["launch"][name] = first_pose(checkpoint, backend, precision)
    report["process"] = _rss_mb()
    report["targets"] = target_checks(report)
    report["load_average_end"] = list(os.getloadavg())
    return report


def _cost(entry: dict[str, float] | None) -> str:
    """'p50 / p99' in ms, or a dash."""
    return "       -" if entry is None else f"{entry['p50_ms']:7.3f} / {entry['p99_ms']:7.3f}"


def format_report(report: dict[str, Any]) -> str:
    """The report as the text `gesturecast bench` prints."""
    m = report["model"]
    lines = [f"model: {m['spec']} (config {m['config']}, {m['weights']} weights), {m['joints']} joints, "
             f"pose dim {m['pose_dim']}, generator {m['generator_fp32_mb']:.1f} MB fp32",
             f"machine: {report['machine']['cpu']}, {report['machine']['cores']} cores, 1 intra-op thread; "
             f"load average {report['load_average_start'][0]:.2f} at start, {report['load_average_end'][0]:.2f} at end; "
             f"read bandwidth {report['machine']['read_bandwidth_gb_s']:.1f} GB/s -> fp32 generator floor "
             f"{report['machine']['generator_fp32_floor_ms']:.2f} ms",
             "", "per frame, ms p50 / p99       " + "".join(f"{name:>20}" for name in report["frame"])]
    for part in COMPONENTS:
        lines.append(f"  {part:<28}" + "".join(f"{_cost(f['components'][part]):>20}" for f in report["frame"].values()))
    lines.append(f"  {'sum of parts (p50)':<28}" + "".join(f"{f['component_sum_p50_ms']:>20.3f}" for f in report["frame"].values()))
    lines.append(f"  {'whole frame (real path)':<28}" + "".join(f"{_cost(f['frame']):>20}" for f in report["frame"].values()))
    lines.append(f"  {'real-time factor (p50)':<28}" + "".join(f"{f['real_time_factor']:>20.4f}" for f in report["frame"].values()))
    lines += ["", "batched model step (encoder + generator), ms p50 / p99"]
    for batch in BATCHES:
        lines.append(f"  B = {batch:<24}" + "".join(f"{_cost(b['steps'][str(batch)]):>20}" for b in report["batched"].values()))
    lines.append(f"  {'streams at 30 fps (step)':<28}" + "".join(f"{b['streams_at_30fps']:>20}" for b in report["batched"].values()))
    lines.append(f"  {'  + per-stream work':<28}" + "".join(f"{b['streams_at_30fps_with_per_stream_work']:>20}"
                                                         for b in report["batched"].values()))
    lines.append(f"  {'  + ..., decode batched':<28}" + "".join(f"{b['streams_at_30fps_with_batched_decode']:>20}"
                                                             for b in report["batched"].values()))
    lines.append("  batched decode p50 / p99: " + ", ".join(f"B={b} {_cost(c).strip()}"
                                                           for b, c in report["batched_decode"].items()))
    lines += ["", "B avatars in one process, whole frame (the path of stream --avatars), ms p50 / p99"
              + "".join(f"{name:>20}" for name in report["avatars"])]
    for batch in BATCHES:
        lines.append(f"  B = {batch:<24}" + "".join(f"{_cost(a['frames'][str(batch)]):>20}"
                                                    for a in report["avatars"].values()))
    lines.append(f"  {'avatars at 30 fps (p99)':<28}" + "".join(f"{a['streams_at_30fps']:>20}"
                                                             for a in report["avatars"].values()))
    lines += ["  (the streams targets count these; the batched-step estimates above include onnx, which --avatars "
              "does not batch)", "", "offline generate: " + ", ".join(f"{name} {o['x_real_time']:.1f}x real time"
                                                   for name, o in report["offline"].items()),
              "launch to first pose: " + ", ".join(f"{name} {l['first_pose_s']:.2f} s (RSS {l['rss_mb']:.0f} MB)"
                                                   for name, l in report["launch"].items()),
              f"this process: RSS {report['process']['rss_mb']:.0f} MB, peak {report['process']['peak_rss_mb']:.0f} MB"]
    targets = report["targets"]
    size = f"the {targets['stated_for']} " + ("model" if targets["stated_for"] == "default" else "size")
    lines += ["", f"targets (stated for {size}" + ("" if targets["applies"] else "; this run is not that size") + "):"]
    for name, check in targets["checks"].items():
        lines.append(f"  {name:<28} target {check['target']:>6}  measured {check['measured']:>8.3f}  "
                     + ("met" if check["met"] else "MISSED"))
    lines += [f"skipped {name}: {why}" for name, why in report["skipped"].items()]
    if m["weights"].startswith("random"):
        lines.append("note: random (untrained) weights: costs do not depend on the weights' values")
    return "\n".join(lines)
