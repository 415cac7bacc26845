"""Opening input files safely: only regular files are read (a FIFO would block forever, a device never end),
and an output is never one of the inputs."""

from __future__ import annotations

import os
import stat
from collections.abc import Iterable
from pathlib import Path

from gesturecast.model.core.errors import InputFileError


def require_regular_file(path: str | os.PathLike[str]) -> None:
    """Raise InputFileError naming `path` unless it is an existing regular file (links followed)."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise InputFileError(path, "no such file") from None
    except OSError as exc:
        raise InputFileError(path, f"cannot read: {exc.strerror or exc}") from None
    if not stat.S_ISREG(mode):
        kind = "a folder" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode) else "a device or socket"
        raise InputFileError(path, f"cannot read: it is {kind}, not a regular file")


def read_regular_bytes(path: str | os.PathLike[str]) -> bytes:
    """The bytes of a regular file; InputFileError naming it when it is missing, unreadable or not a regular file."""
    require_regular_file(path)
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise InputFileError(path, f"cannot read: {exc.strerror or exc}") from None


def same_file(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
    """Whether two paths name the same file: the same inode when both exist, else the same resolved path."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def refuse_output_among_inputs(output: str | os.PathLike[str], inputs: Iterable[str | os.PathLike[str] | None]) -> None:
    """Raise InputFileError naming `output` when it is one of `inputs` (None entries are skipped): writing it
    would destroy the input being read."""
    for source in inputs:
        if source is not None and same_file(output, source):
            raise InputFileError(output, f"is also an input ({source}); choose another output file")
