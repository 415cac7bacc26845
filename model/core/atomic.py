"""Atomic file output: write under a temporary name in the same folder, rename into place at the end,
so a failure or Ctrl-C never leaves a half-written file under the final name."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from gesturecast.model.core.errors import InputFileError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def check_writable(path: str | os.PathLike[str]) -> None:
    """Raise InputFileError unless `path` can be written as a file: its folder exists and is writable, and
    it is not a folder itself. Call it before long work whose result goes there."""
    path = Path(path)
    folder = path.parent
    if not folder.is_dir():
        raise InputFileError(path, f"cannot write: folder {folder} does not exist")
    if path.is_dir():
        raise InputFileError(path, "cannot write: it is a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputFileError(path, f"cannot write: no permission to create files in {folder}")


@contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "w") -> Iterator[IO]:
    """Open a temporary sibling of `path` for writing (text "w" or binary "wb"); on success it replaces
    `path` with the usual permissions (0666 minus the umask), on any exception it is deleted."""
    path = Path(path)
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        encoding = None if "b" in mode else "utf-8"
        with os.fdopen(handle, mode, encoding=encoding, **({} if "b" in mode else {"newline": "\n"})) as stream:
            yield stream
        os.chmod(temporary, 0o666 & ~_umask())
        os.replace(temporary, path)
    except OSError as exc:
        Path(temporary).unlink(missing_ok=True)
        if exc.filename is None:  # a failed write (full disk) names no file: name the one being written
            raise OSError(exc.errno, exc.strerror, str(path)) from exc
        raise
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
