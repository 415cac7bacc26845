"""The avatars file is bounded: at most MAX_AVATARS avatars, no two recording to one file or sending to one UDP
port (hosts resolved, OSC and VMC alike), temperatures finite and in range; each refusal names the file and the
avatar. Real files in tmp_path; no model is loaded (the file is refused before anything opens)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from gesturecast.model.core.errors import InputFileError
from gesturecast.stream.live.avatars import MAX_AVATARS, parse_avatars


def _avatar(name: str, **keys: object) -> str:
    lines = [f'[[avatar]]\nname = "{name}"\nwav = "{name}.wav"']
    lines += [f"{key} = {value}" if not isinstance(value, str) else f'{key} = "{value}"' for key, value in keys.items()]
    return "\n".join(lines) + "\n"


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "avatars.toml"
    path.write_text(text)
    return path


def test_more_avatars_than_the_cap_are_refused_at_once(tmp_path: Path) -> None:
    path = _write(tmp_path, "".join(_avatar(f"a{k}", osc=f"127.0.0.1:{10000 + k}") for k in range(10_000)))
    started = time.monotonic()
    with pytest.raises(InputFileError) as refused:
        parse_avatars(path)
    assert time.monotonic() - started < 10.0
    message = str(refused.value)
    assert str(path) in message and f"avatar {MAX_AVATARS + 1} 'a{MAX_AVATARS}'" in message
    assert f"at most {MAX_AVATARS} avatars" in message and "\n" not in message
    capped = _write(tmp_path, "".join(_avatar(f"a{k}", osc=f"127.0.0.1:{10000 + k}") for k in range(MAX_AVATARS)))
    assert len(parse_avatars(capped)) == MAX_AVATARS


CLASHES = [
    (
        "record",
        _avatar("a", record="take.bvh") + _avatar("b", record="./sub/../take.bvh"),
        "avatars 'a' and 'b' have the same record file",
    ),
    (
        "localhost",
        _avatar("a", osc="localhost:9101") + _avatar("b", osc="127.0.0.1:9101"),
        "avatars 'a' and 'b' have the same osc destination localhost:9101",
    ),
    (
        "osc-on-vmc",
        _avatar("a", osc="127.0.0.1:9102") + _avatar("b", vmc="localhost:9102"),
        "('b': vmc destination localhost:9102): both reach 127.0.0.1 port 9102 over UDP",
    ),
    (
        "temperature-inf",
        _avatar("a", temperature=float("inf")),
        "avatar 'a': temperature must be a number from 0 to 10",
    ),
    ("temperature-nan", _avatar("a", temperature=float("nan")), "avatar 'a': temperature must be a number from 0"),
    ("temperature-big", _avatar("a", temperature=11), "avatar 'a': temperature must be a number from 0 to 10, got 11"),
]


@pytest.mark.parametrize("text, needle", [(text, needle) for _, text, needle in CLASHES], ids=[c[0] for c in CLASHES])
def test_clashing_or_absurd_avatars_are_one_line_naming_file_and_avatar(tmp_path: Path, text: str, needle: str) -> None:
    (tmp_path / "sub").mkdir()
    path = _write(tmp_path, text)
    with pytest.raises(InputFileError) as refused:
        parse_avatars(path)
    message = str(refused.value)
    assert str(path) in message and needle in message and "\n" not in message, message


def test_different_transports_and_files_may_share_numbers(tmp_path: Path) -> None:
    text = (
        _avatar("a", osc="127.0.0.1:9201", record="a.bvh", temperature=10)
        + _avatar("b", ws="127.0.0.1:9201", record="b.bvh")
        + _avatar("c", osc="127.0.0.1:9202")
    )
    assert [spec.name for spec in parse_avatars(_write(tmp_path, text))] == ["a", "b", "c"]  # UDP 9201 vs TCP 9201
