"""Inputs are read only from regular files, and no output may be one of the inputs (real FIFOs, real CLI runs)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from gesturecast.model.core.atomic import check_writable
from gesturecast.model.core.errors import InputFileError
from gesturecast.model.core.toml_file import read_toml
from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.geometry.bvh import read_bvh

DATA = Path(__file__).resolve().parents[2] / "data"
CLI = [sys.executable, "-m", "gesturecast.stream.cli"]


@pytest.mark.parametrize("reader", [read_toml, load_audio, read_bvh])
def test_a_fifo_is_refused_without_opening_it(reader: object, tmp_path: Path) -> None:
    fifo = tmp_path / "input"
    os.mkfifo(fifo)  # opening it for reading would block until a writer comes: the test would hang
    with pytest.raises(InputFileError, match="it is a FIFO, not a regular file"):
        reader(fifo)


def test_an_output_that_is_an_input_is_refused(tmp_path: Path) -> None:
    wav = tmp_path / "speech.wav"
    wav.write_bytes((DATA / "speech" / "arctic_a0007.wav").read_bytes())
    with pytest.raises(InputFileError, match=r"is also an input"):
        check_writable(tmp_path / "." / "speech.wav", inputs=[wav])
    link = tmp_path / "link.wav"
    link.symlink_to(wav)
    with pytest.raises(InputFileError, match=r"is also an input"):
        check_writable(link, inputs=[None, wav])
    check_writable(tmp_path / "out.bvh", inputs=[wav, None])


@pytest.mark.parametrize(
    "command",
    [
        ["generate", "--wav", "{wav}", "--out", "{wav}"],
        ["stream", "--wav", "{wav}", "--record", "{wav}", "--fast", "--duration", "1"],
    ],
)
def test_the_cli_never_writes_over_its_input(command: list[str], tmp_path: Path) -> None:
    wav = tmp_path / "speech.wav"
    original = (DATA / "speech" / "arctic_a0007.wav").read_bytes()
    wav.write_bytes(original)
    done = subprocess.run(CLI + [part.format(wav=wav) for part in command], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"gesturecast {command[0]}: error: {wav}: is also an input ({wav}); choose another output file"
    ]
    assert wav.read_bytes() == original


def test_the_avatars_file_as_a_fifo_is_refused(tmp_path: Path) -> None:
    fifo = tmp_path / "avatars.toml"
    os.mkfifo(fifo)
    done = subprocess.run(
        CLI + ["stream", "--avatars", str(fifo), "--duration", "1"], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 2 and "it is a FIFO, not a regular file" in done.stderr
    assert "Traceback" not in done.stderr
