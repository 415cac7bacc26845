"""The one TOML reader: tables back, and every failure an InputFileError naming the file and, for syntax, the line."""

from __future__ import annotations

from pathlib import Path

import pytest

from gesturecast.model.core.errors import InputFileError
from gesturecast.model.core.toml_file import parse_toml, read_toml, read_toml_text


def test_reads_tables_and_keeps_the_text(tmp_path: Path) -> None:
    path = tmp_path / "good.toml"
    path.write_text('name = "x"\n[train]\nlr = 1e-4\ndrop = ["*End"]\n', encoding="utf-8")
    data, text = read_toml(path)
    assert data == {"name": "x", "train": {"lr": 1e-4, "drop": ["*End"]}}
    assert text == path.read_text(encoding="utf-8")


def test_a_syntax_error_names_the_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text('name = "x"\n\n[train\nlr = 1\n', encoding="utf-8")
    with pytest.raises(InputFileError) as caught:
        read_toml(path)
    assert str(caught.value).startswith(f"{path}:3: invalid TOML: ")
    assert (caught.value.path, caught.value.line) == (path, 3)
    with pytest.raises(InputFileError, match=r"^<text>:1: invalid TOML"):
        parse_toml("a = = 1\n", "<text>")


def test_missing_unreadable_and_non_utf8_files(tmp_path: Path) -> None:
    with pytest.raises(InputFileError, match=r"absent\.toml: no such file"):
        read_toml_text(tmp_path / "absent.toml")
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    with pytest.raises(InputFileError, match=r"folder\.toml: cannot read: "):
        read_toml_text(folder)
    latin = tmp_path / "latin.toml"
    latin.write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    with pytest.raises(InputFileError, match=r"latin\.toml: not UTF-8 text"):
        read_toml(latin)
