"""One-file checkpoints: weights, model config, normalisation statistics, skeleton, named style
embeddings and (for resuming) the training state — plain data and tensors only, written by `torch.save` and read
without torch (model/nets/torch_archive.py: the tensors come back as numpy arrays, and a checkpoint that carries
code is refused, never run). Before reading, the archive's checksums are verified; after, its numbers are checked
against sane ranges."""

from __future__ import annotations

import math
import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from gesturecast.model.core.atomic import atomic_write
from gesturecast.model.core.errors import InputFileError
from gesturecast.model.nets.torch_archive import read_torch_archive

FORMAT = "gesturecast-checkpoint"
VERSION = 1
REQUIRED = ("config", "pose_dim", "state_dict", "normalizers", "skeleton", "data", "styles")
MIN_FPS, MAX_FPS = 1.0, 240.0
MAX_POSE_DIM = 65536


def as_tensors(value: Any) -> Any:
    """`value` with every numpy array inside dicts, lists and tuples made a torch tensor (what `torch.save` and a
    resumed optimizer take; `load_checkpoint` gives arrays back)."""
    import torch

    if isinstance(value, np.ndarray):
        return torch.from_numpy(value)
    if isinstance(value, dict):
        return type(value)((key, as_tensors(item)) for key, item in value.items())
    if isinstance(value, (list, tuple)):
        return type(value)(as_tensors(item) for item in value)
    return value


def save_checkpoint(path: str | Path, content: dict[str, Any]) -> None:
    """Write `content` (the REQUIRED keys, plus optional "training"; tensors or numpy arrays) atomically to `path`."""
    import torch

    missing = [key for key in REQUIRED if key not in content]
    if missing:
        raise ValueError(f"checkpoint content lacks {missing}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, "wb") as handle:
        torch.save(as_tensors({"format": FORMAT, "version": VERSION, **content}), handle)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read and validate a checkpoint, its tensors as numpy arrays; every failure is an `InputFileError` naming
    the file."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "checkpoint not found")
    _verify_archive(path)
    try:
        with zipfile.ZipFile(path) as archive:
            content = read_torch_archive(archive)
    except pickle.UnpicklingError:
        raise InputFileError(
            path,
            "refused: the checkpoint holds pickled objects that could run code "
            "(only tensors and plain data are accepted)",
        ) from None
    except Exception:  # damaged pickle bytes escape the unpickler as struct.error, IndexError, TypeError, ...
        raise InputFileError(path, "corrupt or not a gesturecast checkpoint") from None
    if not isinstance(content, dict) or content.get("format") != FORMAT:
        raise InputFileError(path, "not a gesturecast checkpoint")
    if content.get("version") != VERSION:
        raise InputFileError(
            path,
            f"checkpoint format version {content.get('version')} is not supported "
            f"(this gesturecast reads version {VERSION})",
        )
    missing = [key for key in REQUIRED if key not in content]
    if missing:
        raise InputFileError(path, f"checkpoint lacks {', '.join(missing)}")
    _check_numbers(path, content)
    return content


def _verify_archive(path: Path) -> None:
    """Check that the file is a zip archive and the CRC of every member, so a damaged (bit-flipped) file is refused
    rather than loaded with wrong weights."""
    if not zipfile.is_zipfile(path):
        raise InputFileError(path, "corrupt or not a gesturecast checkpoint (not a zip archive)")
    try:
        with zipfile.ZipFile(path) as archive:
            damaged = archive.testzip()
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, NotImplementedError) as exc:
        raise InputFileError(path, f"corrupt checkpoint (damaged archive: {exc})") from None
    if damaged is not None:
        raise InputFileError(path, f"corrupt checkpoint: {damaged} fails its checksum (the file is damaged)")


def _finite_array(path: Path, what: str, value: Any) -> np.ndarray:
    """`value` as a float array, or an error naming `what` when it is not numeric or not all finite."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputFileError(path, f"checkpoint {what} is not a list of numbers") from None
    if not np.isfinite(array).all():
        raise InputFileError(path, f"checkpoint {what} holds NaN or infinite values")
    return array


def _check_numbers(path: Path, content: dict[str, Any]) -> None:
    """Refuse numbers no trained model has: a frame rate outside MIN_FPS..MAX_FPS, an absurd pose size,
    non-finite weights, normalisers, rest pose or style vectors, or a non-positive standard deviation."""
    data, pose_dim = content["data"], content["pose_dim"]
    if not isinstance(data, dict):
        raise InputFileError(path, "checkpoint data section is not a mapping")
    fps = data.get("fps")
    if (
        isinstance(fps, bool)
        or not isinstance(fps, (int, float))
        or not (math.isfinite(fps) and MIN_FPS <= fps <= MAX_FPS)
    ):
        raise InputFileError(
            path, f"checkpoint data.fps is {fps!r}: a model's frame rate must be {MIN_FPS:g} to {MAX_FPS:g} fps"
        )
    if isinstance(pose_dim, bool) or not isinstance(pose_dim, int) or not 1 <= pose_dim <= MAX_POSE_DIM:
        raise InputFileError(path, f"checkpoint pose_dim is {pose_dim!r}: expected a whole number 1..{MAX_POSE_DIM}")
    if not isinstance(content["state_dict"], dict):
        raise InputFileError(path, "checkpoint state_dict is not a mapping of tensors")
    for name, weight in content["state_dict"].items():
        if isinstance(weight, np.ndarray) and weight.dtype.kind == "f" and not np.isfinite(weight).all():
            raise InputFileError(path, f"checkpoint weight {name} holds NaN or infinite values")
    if "rest_pose" in data:
        _finite_array(path, "data.rest_pose", data["rest_pose"])
    normalizers = content["normalizers"]
    for part in ("audio", "motion"):
        stats = normalizers.get(part) if isinstance(normalizers, dict) else None
        if not isinstance(stats, dict) or "mean" not in stats or "std" not in stats:
            raise InputFileError(path, f"checkpoint lacks the {part} normaliser's mean and std")
        _finite_array(path, f"normalizers.{part}.mean", stats["mean"])
        if not (_finite_array(path, f"normalizers.{part}.std", stats["std"]) > 0).all():
            raise InputFileError(path, f"checkpoint normalizers.{part}.std holds a zero or negative value")
    if not isinstance(content["styles"], dict):
        raise InputFileError(path, "checkpoint styles is not a mapping of names to vectors")
    for name, style in content["styles"].items():
        if not isinstance(style, dict) or "mu" not in style or "logvar" not in style:
            raise InputFileError(path, f"checkpoint style {name!r} lacks mu or logvar")
        for key in ("mu", "logvar"):
            _finite_array(path, f"style {name!r} {key}", style[key])
