"""User-facing errors: the CLI prints these as one line and exits with code 2, without a traceback."""

from __future__ import annotations

from pathlib import Path


class GesturecastError(Exception):
    """An expected mistake in the user's input (a bad file, option or address)."""


class InputFileError(GesturecastError, ValueError):
    """A file that cannot be used; the message names the file (and the line when known)."""

    def __init__(self, path: str | Path, problem: str, line: int | None = None) -> None:
        where = f"{path}:{line}" if line is not None else f"{path}"
        super().__init__(f"{where}: {problem}")
        self.path = Path(path)
        self.line = line
        self.problem = problem
