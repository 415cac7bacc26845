"""Bad input to every command: one line naming the file and the problem, exit code 2, no traceback,
no partial output."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
import torch

from gesturecast.stream.cli import main


class _RunsCode:
    """An object whose unpickling would run a shell command (it must never run)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


@pytest.fixture()
def bad_files(tmp_path, data_dir, trained_run, prepared_take):
    files = {
        "prepared": prepared_take,
        "model": trained_run / "model.pt",
        "wav": data_dir / "speech/arctic_a0007.wav",
        "notaudio": tmp_path / "notaudio.wav",
        "corrupt": tmp_path / "corrupt.pt",
        "pickled": tmp_path / "pickled.pt",
        "marker": tmp_path / "pwned",
        "otherbvh": data_dir / "bvh/test_mocapbank.bvh",  # no shipped skeleton map covers it
        "badtoml": tmp_path / "bad.toml",
        "emptywav": tmp_path / "empty.wav",
        "out": tmp_path / "out.bvh",
        "emptydir": tmp_path / "empty",
        "brokenprep": tmp_path / "brokenprep",
    }
    files["notaudio"].write_text("this is not audio")
    files["corrupt"].write_bytes(np.random.default_rng(0).bytes(5000))
    torch.save({"format": "gesturecast-checkpoint", "payload": _RunsCode(files["marker"])}, files["pickled"])
    files["badtoml"].write_text("name = 'x'\n[train\nlr = 1\n")
    sf.write(files["emptywav"], np.zeros(0, dtype=np.float32), 16000)
    files["emptydir"].mkdir()
    files["brokenprep"].mkdir()
    (files["brokenprep"] / "manifest.json").write_text('{"format": "gesturecast-prepared",\n  "version": 1,,}')
    return files


CASES = [
    (
        "generate missing wav",
        ["generate", "--model", "{model}", "--wav", "{emptydir}/nope.wav", "--out", "{out}"],
        "nope.wav",
    ),
    ("generate non-audio", ["generate", "--model", "{model}", "--wav", "{notaudio}", "--out", "{out}"], "notaudio.wav"),
    ("generate empty wav", ["generate", "--model", "{model}", "--wav", "{emptywav}", "--out", "{out}"], "empty.wav"),
    ("generate missing model", ["generate", "--model", "{emptydir}/m.pt", "--wav", "{wav}", "--out", "{out}"], "m.pt"),
    ("generate corrupt model", ["generate", "--model", "{corrupt}", "--wav", "{wav}", "--out", "{out}"], "corrupt.pt"),
    ("generate pickled model", ["generate", "--model", "{pickled}", "--wav", "{wav}", "--out", "{out}"], "refused"),
    (
        "generate unknown style",
        ["generate", "--model", "{model}", "--wav", "{wav}", "--style", "shouty", "--out", "{out}"],
        "shouty",
    ),
    (
        "generate foreign skeleton",
        ["generate", "--model", "{model}", "--wav", "{wav}", "--style", "{otherbvh}", "--out", "{out}"],
        "test_mocapbank.bvh",
    ),
    (
        "generate bad blend",
        ["generate", "--model", "{model}", "--wav", "{wav}", "--blend", "calm", "--out", "{out}"],
        "STYLE:WEIGHT",
    ),
    ("prepare not a folder", ["prepare", "{wav}", "--format", "folder", "--out", "{emptydir}/p"], "arctic_a0007.wav"),
    ("prepare no takes", ["prepare", "{emptydir}", "--format", "zeggs", "--out", "{emptydir}/p"], "no .bvh"),
    (
        "train unprepared data",
        ["train", "--config", "small", "--data", "{emptydir}", "--out", "{emptydir}/run"],
        "manifest",
    ),
    (
        "train broken manifest",
        ["train", "--config", "small", "--data", "{brokenprep}", "--out", "{emptydir}/run"],
        "manifest.json:2: invalid JSON",
    ),
    (
        "train init corrupt",
        ["train", "--config", "small", "--data", "{prepared}", "--out", "{emptydir}/run", "--init", "{corrupt}"],
        "corrupt.pt",
    ),
    (
        "train init pickled",
        ["train", "--config", "small", "--data", "{prepared}", "--out", "{emptydir}/run", "--init", "{pickled}"],
        "refused",
    ),
    (
        "train bad toml",
        ["train", "--config", "{badtoml}", "--data", "{emptydir}", "--out", "{emptydir}/run"],
        "bad.toml",
    ),
    ("model-info missing config", ["model-info", "--config", "{emptydir}/c.toml"], "c.toml"),
]


@pytest.mark.parametrize("name, argv, needle", CASES, ids=[c[0] for c in CASES])
def test_one_line_error(bad_files, capsys, name, argv, needle):
    argv = [a.format(**bad_files) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "error:" in err and needle in err, err
    assert not bad_files["out"].exists()
    assert not bad_files["marker"].exists()
    assert not (bad_files["emptydir"] / "p").exists() and not (bad_files["emptydir"] / "run").exists()


def test_errors_from_a_real_process_carry_no_traceback(bad_files):
    cmd = [
        sys.executable,
        "-m",
        "gesturecast.stream.cli",
        "generate",
        "--model",
        str(bad_files["pickled"]),
        "--wav",
        str(bad_files["wav"]),
        "--out",
        str(bad_files["out"]),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "pickled.pt" in proc.stderr
    assert not bad_files["marker"].exists()
