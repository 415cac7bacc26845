"""One-file checkpoints: weights, model config, normalisation statistics, skeleton, named style
embeddings and (for resuming) the training state — plain data and tensors only, so loading uses
`torch.load(weights_only=True)` and a checkpoint that carries code is refused, never run."""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import torch

from gesturecast.model.core.atomic import atomic_write
from gesturecast.model.core.errors import InputFileError

FORMAT = "gesturecast-checkpoint"
VERSION = 1
REQUIRED = ("config", "pose_dim", "state_dict", "normalizers", "skeleton", "data", "styles")


def save_checkpoint(path: str | Path, content: dict[str, Any]) -> None:
    """Write `content` (the REQUIRED keys, plus optional "training") atomically to `path`."""
    missing = [key for key in REQUIRED if key not in content]
    if missing:
        raise ValueError(f"checkpoint content lacks {missing}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, "wb") as handle:
        torch.save({"format": FORMAT, "version": VERSION, **content}, handle)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read and validate a checkpoint; every failure is an `InputFileError` naming the file."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "checkpoint not found")
    try:
        content = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        raise InputFileError(path, "refused: the checkpoint holds pickled objects that could run code "
                                   "(only tensors and plain data are accepted)") from None
    except (RuntimeError, EOFError, OSError, ValueError, KeyError):
        raise InputFileError(path, "corrupt or not a gesturecast checkpoint") from None
    if not isinstance(content, dict) or content.get("format") != FORMAT:
        raise InputFileError(path, "not a gesturecast checkpoint")
    if content.get("version") != VERSION:
        raise InputFileError(path, f"checkpoint format version {content.get('version')} is not supported "
                                   f"(this gesturecast reads version {VERSION})")
    missing = [key for key in REQUIRED if key not in content]
    if missing:
        raise InputFileError(path, f"checkpoint lacks {', '.join(missing)}")
    return content
