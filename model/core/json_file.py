"""Reading the project's JSON files (manifests, style maps) with errors that name the file and line."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from gesturecast.model.core.errors import InputFileError


def read_json(path: str | Path) -> Any:
    """The parsed content of a UTF-8 JSON file; an InputFileError names the file (and line) when it is not one."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise InputFileError(path, f"invalid JSON: {exc.msg}", line=exc.lineno) from None
    except UnicodeDecodeError:
        raise InputFileError(path, "invalid JSON: not UTF-8 text") from None
