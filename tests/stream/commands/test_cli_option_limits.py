"""Option values and audio the libraries cannot take are one line naming the problem (and the file), exit code 2, no
traceback: a seed beyond torch's 64 bits, zero threads, a device this build or machine lacks, a WAV shorter than a pose
frame and a float WAV of absurd amplitude."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
import torch

from gesturecast.stream.cli import main
from helpers.data import ARCTIC

BIG_SEED = str(2**70)


def _one_line_error(argv: list[str], capsys: pytest.CaptureFixture[str], expected: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and expected in err, err


@pytest.fixture
def short_wav(tmp_path: Path) -> Path:
    path = tmp_path / "short.wav"
    sf.write(path, np.zeros(500, dtype=np.float32), 16000)  # 31 ms: not one pose frame
    return path


@pytest.fixture
def loud_wav(tmp_path: Path) -> Path:
    path = tmp_path / "loud.wav"
    sf.write(path, np.full(16000, 1e300), 16000, subtype="DOUBLE")
    return path


@pytest.mark.parametrize("seed", [BIG_SEED, "-1"])
@pytest.mark.parametrize("command", ["generate", "stream"])
def test_a_seed_outside_64_bits(command: str, seed: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["--out", str(tmp_path / "out.bvh"), "--variations", "2"] if command == "generate" else ["--fast"]
    _one_line_error(
        [command, "--wav", str(ARCTIC[0]), "--seed", seed, *args],
        capsys,
        f"--seed must be a whole number from 0 to {2**63 - 1 - (command == 'generate')}, got {seed}",
    )
    assert not (tmp_path / "out.bvh").exists()


def test_the_largest_seed_is_accepted(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(
            [
                "generate",
                "--wav",
                str(ARCTIC[0]),
                "--seed",
                str(2**63 - 2),
                "--variations",
                "2",
                "--out",
                str(tmp_path / "out.bvh"),
            ]
        )
        == 0
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out_01.bvh", "out_02.bvh"]


@pytest.mark.parametrize(
    ("option", "expected"),
    [
        (["--threads", "0"], "--threads must be at least 1, got 0"),
        (["--device", "bogus"], "--device bogus: not usable here"),
        pytest.param(
            ["--device", "cuda"],
            "--device cuda: not usable here",
            marks=pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a usable CUDA device"),
        ),
    ],
)
def test_train_options_this_machine_cannot_honour(
    option: list[str], expected: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _one_line_error(
        ["train", "--config", "small", "--data", str(tmp_path / "nowhere"), "--out", str(tmp_path / "run"), *option],
        capsys,
        expected,
    )
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("command", ["generate", "stream"])
def test_a_wav_shorter_than_a_pose_frame_names_the_file(
    command: str, short_wav: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["--out", str(tmp_path / "out.bvh")] if command == "generate" else ["--fast"]
    _one_line_error(
        [command, "--wav", str(short_wav), *args],
        capsys,
        f"{short_wav}: is 0.031 s long: too short to gesture to (at least 0.1 s)",
    )


@pytest.mark.parametrize("command", ["generate", "stream"])
def test_an_absurd_amplitude_names_the_file(
    command: str, loud_wav: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["--out", str(tmp_path / "out.bvh")] if command == "generate" else ["--fast"]
    _one_line_error([command, "--wav", str(loud_wav), *args], capsys, f"{loud_wav}: peak amplitude 1e+300 is absurd")


def test_as_a_real_process_there_is_no_traceback(tmp_path: Path) -> None:
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "gesturecast.stream.cli",
            "generate",
            "--wav",
            str(ARCTIC[0]),
            "--seed",
            BIG_SEED,
            "--out",
            str(tmp_path / "out.bvh"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip() == (
        f"gesturecast generate: error: --seed must be a whole number from 0 to {2**63 - 1}, got {BIG_SEED}"
    )
