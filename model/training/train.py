"""Training (`gesturecast train`): RAdam with step decay on batches of windows, the generator always
run on its own predictions, metrics to RUN/metrics.jsonl, checkpoints that resume exactly.

Launched by `torchrun` (WORLD_SIZE > 1) it trains with DistributedDataParallel, one process per
device, each drawing its own windows; rank 0 logs and writes checkpoints."""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist

from gesturecast.model.core.atomic import atomic_write
from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.core.interrupts import interrupt_on_signals, signals_deferred
from gesturecast.model.core.progress import Progress
from gesturecast.model.features.hand_share import hand_reading
from gesturecast.model.features.motion_features import FeatureLayout, Normalizer, rest_pose
from gesturecast.model.geometry.skeleton import Skeleton
from gesturecast.model.inference.torch_step import weights_mismatch
from gesturecast.model.nets.checkpoint import as_tensors, load_checkpoint, save_checkpoint
from gesturecast.model.nets.config import ModelConfig, TrainConfig
from gesturecast.model.nets.networks import GestureModel
from gesturecast.model.training.choice_prior import fit_choice_prior
from gesturecast.model.training.dataset import PreparedData, WindowSampler
from gesturecast.model.training.losses import GestureLoss, WorldScales

LAST = "last.pt"
FINAL = "model.pt"
METRICS = "metrics.jsonl"
STYLE_CLIPS = 8
STYLE_CLIP_FRAMES = 256
#: Share of training windows that start from the rest pose instead of the frame before them (as a stream starts).
SEED_REST_POSE = 0.5
#: Every how many frames the rest pose search looks at (all of a large corpus would be slow and change nothing).
REST_POSE_STRIDE = 4


@dataclass
class TrainingSetup:
    """Everything a training run derives from the prepared data."""

    data: PreparedData
    skeleton: Skeleton
    layout: FeatureLayout
    audio_norm: Normalizer
    motion_norm: Normalizer
    scales: WorldScales
    rest: torch.Tensor  # (D,) the normalised rest pose: y_{-1} of every stream and of the seeded training windows

    @classmethod
    def from_data(cls, data: PreparedData) -> TrainingSetup:
        """Read skeleton, layout, normalisers and world scales from the manifest; find the rest pose."""
        m = data.manifest
        layout, motion_norm = FeatureLayout.from_dict(m["layout"]), Normalizer.from_dict(m["normalizers"]["motion"])
        frames = np.concatenate([take.motion[a:b:REST_POSE_STRIDE] for take in data.takes for a, b in take.segments])
        rest = torch.from_numpy(motion_norm.apply(rest_pose(frames, layout))).float()
        return cls(
            data,
            Skeleton.from_dict(m["skeleton"]),
            layout,
            Normalizer.from_dict(m["normalizers"]["audio"]),
            motion_norm,
            WorldScales(**m["world_scales"]),
            rest,
        )

    def window_args(self, tc: TrainConfig) -> dict[str, Any]:
        """The WindowSampler arguments (all but the seed) that `tc` asks for on this data."""
        return {
            "data": self.data,
            "window": tc.window,
            "style_min": tc.style_min,
            "style_max": tc.style_max,
            "audio_norm": self.audio_norm,
            "motion_norm": self.motion_norm,
            "style_clip": tc.style_clip,
        }


def style_embeddings(model: GestureModel, setup: TrainingSetup) -> dict[str, dict[str, list[float]]]:
    """One named style per label: the means of mu and of log sigma^2 over up to STYLE_CLIPS exemplar
    clips (the spread lets variations sample around a named style)."""
    rng = np.random.default_rng(0)
    out: dict[str, dict[str, list[float]]] = {}
    model.eval()
    with torch.no_grad():
        for style in setup.data.styles:
            clips = []
            for take in (t for t in setup.data.takes if t.style == style):
                for a, b in take.segments:
                    if b - a >= setup.data.manifest.get("min_style_frames", 64):
                        start = int(rng.integers(a, max(a + 1, b - STYLE_CLIP_FRAMES)))
                        clips.append(take.motion[start : min(b, start + STYLE_CLIP_FRAMES)])
            stats = [
                model.encode_style(setup.motion_norm.apply(torch.from_numpy(c).float()[None]))
                for c in clips[:STYLE_CLIPS]
            ]
            if stats:
                out[style] = {
                    "mu": torch.cat([mu for mu, _ in stats]).mean(0).tolist(),
                    "logvar": torch.cat([lv for _, lv in stats]).mean(0).tolist(),
                }
    return out


def checkpoint_content(
    model: GestureModel, cfg: ModelConfig, setup: TrainingSetup, styles: dict[str, dict[str, list[float]]]
) -> dict[str, Any]:
    """The inference part of a checkpoint (see gesturecast.model.nets.checkpoint)."""
    m = setup.data.manifest
    return {
        "config": cfg.to_dict(),
        "pose_dim": setup.layout.dim,
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "normalizers": m["normalizers"],
        "skeleton": m["skeleton"],
        "data": {
            "full_skeleton": m["full_skeleton"],
            "layout": m["layout"],
            "fps": m["fps"],
            "rest_pose": setup.rest.tolist(),
        },
        "styles": styles,
    }


def _distributed() -> tuple[int, int, torch.device]:
    """(rank, world size, device); initialises the process group under torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1:
        return 0, 1, torch.device("cpu")
    backend = "nccl" if torch.cuda.is_available() else "gloo"
    dist.init_process_group(backend)
    local = int(os.environ.get("LOCAL_RANK", "0"))
    device = torch.device(f"cuda:{local}") if torch.cuda.is_available() else torch.device("cpu")
    if device.type == "cuda":
        torch.cuda.set_device(device)
    return dist.get_rank(), world, device


def resolve_device(name: str) -> torch.device:
    """The torch device `name` when this build and machine can compute on it, else GesturecastError."""
    try:
        device = torch.device(name)
        torch.empty(1, device=device)
    except (RuntimeError, AssertionError, ValueError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise GesturecastError(f"--device {name}: not usable here ({reason})") from None
    return device


def train(
    cfg: ModelConfig,
    data_dir: str | Path,
    run_dir: str | Path,
    max_steps: int | None = None,
    resume: bool = False,
    device: str | None = None,
    init: str | Path | None = None,
    on_log: Callable[[dict[str, float]], None] | None = None,
) -> Path:
    """Train (or resume) a model; returns the path of the final checkpoint RUN/model.pt. `init` starts
    from another checkpoint's weights (fine-tuning: same networks, fresh optimiser and schedule).
    SIGTERM stops it like Ctrl-C (KeyboardInterrupt); a checkpoint being written is finished first."""
    with interrupt_on_signals():
        return _train(cfg, data_dir, run_dir, max_steps, resume, device, init, on_log)


def _train(
    cfg: ModelConfig,
    data_dir: str | Path,
    run_dir: str | Path,
    max_steps: int | None,
    resume: bool,
    device: str | None,
    init: str | Path | None,
    on_log: Callable[[dict[str, float]], None] | None,
) -> Path:
    """The body of `train`."""
    run = Path(run_dir)
    rank, world, dev = _distributed()
    if device is not None and world == 1:
        dev = resolve_device(device)
    tc = cfg.train
    steps = max_steps if max_steps is not None else tc.steps
    setup = TrainingSetup.from_data(PreparedData.load(data_dir))
    torch.manual_seed(tc.seed + rank)
    model = GestureModel(cfg, setup.layout.dim)
    if cfg.generator.hand_choice and model.choice_encoder is not None:
        model.choice_encoder.read_hands(*hand_reading(setup.skeleton.names, setup.layout, setup.motion_norm))
    if init is not None:
        if resume:
            raise GesturecastError("--init starts a new run from other weights; it cannot be combined with --resume")
        _load_weights(Path(init), model)
    model = model.to(dev)
    optimizer = torch.optim.RAdam(model.parameters(), lr=tc.lr)
    schedule = torch.optim.lr_scheduler.StepLR(optimizer, step_size=tc.decay_every, gamma=tc.lr_decay)
    windows = setup.window_args(tc)
    sampler = WindowSampler(**windows, seed=tc.seed + rank)
    rest = setup.rest.to(dev)
    loss_fn = GestureLoss(
        cfg.loss, setup.layout, setup.skeleton, setup.motion_norm, setup.scales, float(setup.data.manifest["fps"])
    )
    step = 0
    if resume:
        step = _restore(run / LAST, cfg, model, optimizer, schedule, sampler)
    elif rank == 0 and (run / LAST).exists():
        raise InputFileError(run, "run folder already holds a training run (use --resume, or another --out)")
    wrapped = torch.nn.parallel.DistributedDataParallel(model) if world > 1 else model
    if rank == 0:
        run.mkdir(parents=True, exist_ok=True)
        _truncate_metrics(run / METRICS, step)
    progress = Progress(max(steps - step, 1), "train")
    started = time.perf_counter()
    while step < steps:
        model.train()
        batch = {k: v.to(dev) for k, v in sampler.sample(tc.batch).items()}
        keep = torch.rand(tc.batch, 1, device=dev) >= SEED_REST_POSE
        y0 = torch.where(keep, batch["prev"], rest)
        pred, mu, logvar, choices = wrapped(batch["audio"], batch["style"], y0, batch["motion"])
        terms = loss_fn(pred, batch["motion"], mu, logvar, step, choices)
        optimizer.zero_grad(set_to_none=True)
        terms["loss"].backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), tc.grad_clip)
        if not torch.isfinite(grad_norm):
            raise GesturecastError(f"training diverged at step {step + 1} (non-finite gradient)")
        optimizer.step()
        schedule.step()
        step += 1
        if rank == 0:
            rate = progress.count / max(time.perf_counter() - started, 1e-9)
            progress.update(1, f"loss {terms['loss'].item():.4f}")
            if step % tc.log_every == 0 or step == steps:
                record = {
                    "step": step,
                    **{k: v.item() for k, v in terms.items()},
                    "lr": schedule.get_last_lr()[0],
                    "grad_norm": float(grad_norm),
                    "steps_per_s": rate,
                }
                with open(run / METRICS, "a") as handle:
                    handle.write(json.dumps(record) + "\n")
                if on_log is not None:
                    on_log(record)
            if step % tc.checkpoint_every == 0 or step == steps:
                with signals_deferred():
                    _save(run, cfg, model, optimizer, schedule, sampler, setup, step)
    if rank == 0:
        progress.close()
        if fit_choice_prior(model, windows, tc.choice_prior_windows, tc.seed) is not None:
            # RUN/model.pt gets the fitted prior; RUN/last.pt keeps the prior as trained, so a resumed run goes on
            # from exactly where training stopped (the prior takes part in the loss with loss.choice_prior_kl)
            with signals_deferred():
                _save_model(run, cfg, model, setup)
    if world > 1:
        dist.barrier()
        dist.destroy_process_group()
    return run / FINAL


def _save(
    run: Path,
    cfg: ModelConfig,
    model: GestureModel,
    optimizer: torch.optim.Optimizer,
    schedule: Any,
    sampler: WindowSampler,
    setup: TrainingSetup,
    step: int,
) -> None:
    """Write RUN/model.pt (inference) and RUN/last.pt (the same plus everything --resume needs)."""
    torch_rng = torch.get_rng_state()
    content = _save_model(run, cfg, model, setup)
    training = {
        "step": step,
        "optimizer": optimizer.state_dict(),
        "schedule": schedule.state_dict(),
        "sampler": sampler.state(),
        "torch_rng": torch_rng,
    }
    _write_checkpoint(run / LAST, {**content, "training": training})


def _save_model(run: Path, cfg: ModelConfig, model: GestureModel, setup: TrainingSetup) -> dict[str, Any]:
    """Write RUN/model.pt (inference) and return its content; torch's RNG state is left as it was."""
    torch_rng = torch.get_rng_state()
    content = checkpoint_content(model, cfg, setup, style_embeddings(model, setup))
    torch.set_rng_state(torch_rng)
    _write_checkpoint(run / FINAL, content)
    return content


def _write_checkpoint(path: Path, content: dict[str, Any]) -> None:
    """save_checkpoint, with torch's wrapping of a failed write (a full disk) turned back into the OSError that
    names the file, and any other failure of the writer into one line."""
    try:
        save_checkpoint(path, content)
    except RuntimeError as exc:
        cause = exc.__cause__ or exc.__context__
        if isinstance(cause, OSError):
            raise OSError(cause.errno, cause.strerror, str(path)) from None
        raise GesturecastError(f"{path}: could not write the checkpoint: {str(exc).strip().splitlines()[0]}") from None


def _load_weights(path: Path, model: GestureModel) -> None:
    """Copy a checkpoint's network weights into `model` (an error names the file when they do not fit)."""
    weights = load_checkpoint(path).get("state_dict")
    problem = weights_mismatch(model.state_dict(), weights)
    if problem is not None:
        raise InputFileError(path, f"its weights do not fit this config and data: {problem}")
    model.load_state_dict(as_tensors(weights))


def _without_cadence(config: dict[str, Any]) -> dict[str, Any]:
    """The config less how often it logs and checkpoints, which a resumed run may change freely."""
    train = {k: v for k, v in config["train"].items() if k not in ("log_every", "checkpoint_every")}
    return {**config, "train": train}


def _restore(
    path: Path,
    cfg: ModelConfig,
    model: GestureModel,
    optimizer: torch.optim.Optimizer,
    schedule: Any,
    sampler: WindowSampler,
) -> int:
    """Load RUN/last.pt into the live objects; returns the step it was written at."""
    if not path.is_file() and (path.parent / METRICS).is_file():
        raise InputFileError(
            path, "checkpoint not found: the run stopped before its first checkpoint (start it again without --resume)"
        )
    content = load_checkpoint(path)
    if "training" not in content:
        raise InputFileError(path, "holds no training state (resume needs last.pt)")
    if _without_cadence(content["config"]) != _without_cadence(cfg.to_dict()):
        raise InputFileError(path, "was trained with a different config")
    model.load_state_dict(as_tensors(content["state_dict"]))
    training = as_tensors(content["training"])
    optimizer.load_state_dict(training["optimizer"])
    schedule.load_state_dict(training["schedule"])
    sampler.set_state(training["sampler"])
    torch.set_rng_state(training["torch_rng"])
    return int(training["step"])


def _truncate_metrics(path: Path, step: int) -> None:
    """Drop metric lines after `step` (a resumed run rewrites them). A torn last line (a full disk or a kill
    mid-write) is dropped too; damage anywhere else is an error naming the line."""
    if not path.exists():
        return
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    kept = []
    for number, line in enumerate(lines, 1):
        try:
            record = json.loads(line) if line.strip() else None
            if record is not None and not isinstance(record.get("step"), int):
                raise ValueError("no step")
        except (ValueError, AttributeError):
            if number == len(lines):
                break
            raise InputFileError(path, "not a metrics line (the file is damaged)", line=number) from None
        if record is not None and record["step"] <= step:
            kept.append(line)
    with atomic_write(path) as handle:
        handle.write("".join(line + "\n" for line in kept))


def with_overrides(cfg: ModelConfig, **train_fields: Any) -> ModelConfig:
    """A copy of `cfg` with some [train] fields replaced (None values are ignored)."""
    fields = {k: v for k, v in train_fields.items() if v is not None}
    return dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, **fields)) if fields else cfg
