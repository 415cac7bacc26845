"""Atomic file output: write under a temporary name in the same folder, rename into place at the end,
so a failure or Ctrl-C never leaves a half-written file under the final name.

Only regular files are ever replaced. A target that is a FIFO or a character device (/dev/null,
/dev/stdout on a terminal or pipe, `mkfifo out.bvh`) is written in place, like a stream: it is never
replaced by a regular file. Any other kind (a block device, a socket, a folder) is refused. A symbolic
link is followed: its target is written, the link itself stays."""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from gesturecast.model.core.errors import InputFileError
from gesturecast.model.core.input_files import refuse_output_among_inputs

_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISBLK, "a block device (refused: it is never written or replaced)"),
    (stat.S_ISSOCK, "a socket"),
)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def is_stream(path: str | os.PathLike[str]) -> bool:
    """Whether `path` exists as a FIFO or character device (written in place); InputFileError when it exists
    as anything else but a regular file, which could not be written without replacing or damaging it."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    if stat.S_ISREG(mode):
        return False
    if stat.S_ISFIFO(mode) or stat.S_ISCHR(mode):
        return True
    kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
    raise InputFileError(path, f"cannot write: it is {kind}")


def check_writable(path: str | os.PathLike[str], inputs: Iterable[str | os.PathLike[str] | None] = ()) -> None:
    """Raise InputFileError unless `path` can be written as a file: its folder exists and is writable, it is not
    a folder itself (or it is a FIFO or device that may be written), and it is none of `inputs`. Call it before
    long work."""
    path = Path(path)
    refuse_output_among_inputs(path, inputs)
    if is_stream(path):
        if not os.access(path, os.W_OK):
            raise InputFileError(path, "cannot write: no permission")
        return
    folder = (Path(os.path.realpath(path)) if path.is_symlink() else path).parent
    if not folder.is_dir():
        raise InputFileError(path, f"cannot write: folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputFileError(path, f"cannot write: no permission to create files in {folder}")


def _open_mode(mode: str) -> dict:
    """open()/fdopen() arguments for text "w" (UTF-8, \\n newlines) or binary "wb"."""
    return {"mode": mode} if "b" in mode else {"mode": mode, "encoding": "utf-8", "newline": "\n"}


@contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "w") -> Iterator[IO]:
    """Open a temporary sibling of `path` for writing (text "w" or binary "wb"); on success it replaces
    `path` with the usual permissions (0666 minus the umask), on any exception it is deleted. A FIFO or
    character device is written in place instead (see the module docstring)."""
    path = Path(path)
    if is_stream(path):
        try:
            with open(path, **_open_mode(mode)) as stream:
                yield stream
        except OSError as exc:
            if exc.filename is None:
                raise OSError(exc.errno, exc.strerror, str(path)) from exc
            raise
        return
    path = Path(os.path.realpath(path)) if path.is_symlink() else path
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(handle, **_open_mode(mode)) as stream:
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
