"""Reading the project's TOML files (model configs, skeleton maps, avatars files) with errors that name the file
and line; tomllib, or tomli on Python 3.10."""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any

from gesturecast.model.core.errors import InputFileError
from gesturecast.model.core.input_files import read_regular_bytes

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised only on Python 3.10
    import tomli as tomllib


def _error_line(error: tomllib.TOMLDecodeError) -> int | None:
    """The line a TOML syntax error points at (parsed from the message: older Pythons lack `lineno`)."""
    found = re.search(r"at line (\d+)", str(error))
    return int(found.group(1)) if found else None


def parse_toml(text: str, where: str | Path) -> dict[str, Any]:
    """The tables of TOML `text` read from `where`; a syntax error is an InputFileError naming `where` and its line."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise InputFileError(where, f"invalid TOML: {error}", line=_error_line(error)) from None


def read_toml_text(path: str | Path) -> str:
    """The UTF-8 text of a TOML file; an InputFileError names the file when it is missing or unreadable."""
    try:
        return read_regular_bytes(path).decode("utf-8")
    except UnicodeDecodeError:
        raise InputFileError(path, "not UTF-8 text") from None


def read_toml(path: str | Path) -> tuple[dict[str, Any], str]:
    """A TOML file's tables and its text (for pointing at the line of a bad value)."""
    text = read_toml_text(path)
    return parse_toml(text, path), text
