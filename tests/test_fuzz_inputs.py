"""Mutation fuzzing of every file gesturecast reads: seeded byte flips, truncations, duplications and extreme values
applied to small valid BVH, WAV, TOML (config, avatars file, skeleton map) and checkpoint files made at test time.
Each reader must load the file or raise GesturecastError (which the CLI prints as one line): any other exception
would be a traceback. A smaller set goes through the real CLI in subprocesses (exit code and one-line stderr)."""

from __future__ import annotations

import io
import re
import signal
import subprocess
import sys
import time
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import soundfile as sf

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.geometry.skeleton_maps import load_skeleton_map
from gesturecast.model.inference.pretrained import default_model_path
from gesturecast.model.nets.checkpoint import load_checkpoint, save_checkpoint
from gesturecast.model.nets.config import load_config
from gesturecast.stream.live.avatars import parse_avatars
from helpers.data import ARCTIC, DATA

#: Mutants per reader (1,550 in all); each reader's share runs in a few seconds.
CASES = {"bvh": 300, "wav": 250, "config": 150, "avatars": 150, "skeleton_map": 100, "checkpoint": 600}
CASE_TIMEOUT_S = 10.0  # one file taking longer is a finding too (a hang or a runaway allocation)
EXTREMES = [
    b"nan",
    b"inf",
    b"-inf",
    b"1e309",
    b"-0",
    b"0",
    b"99999999999999999999999",
    b"-1",
    b"",
    b"\x00",
    b"\xff\xfe",
    b'"',
    b"[",
    b"=",
    b"{",
    b"}",
    b"\n",
]
CONFIG_TEXT = (
    'extends = "small"\nname = "fuzz"\n[generator]\ngru_size = 64\n[loss]\nkl_anneal_steps = 20\n'
    "[train]\nsteps = 10\nbatch = 4\nlr = 1e-3\nlog_every = 1\n"
)


class Hang(Exception):
    """A reader ran past CASE_TIMEOUT_S."""


def mutate(data: bytes, rng: np.random.Generator, text: bool) -> tuple[bytes, str]:
    """One to three random edits of `data` and what they were (for the failure report)."""
    done = []
    for _ in range(int(rng.integers(1, 4))):
        n = len(data)
        kind = rng.choice(["flip", "byte", "truncate", "delete", "duplicate", "insert"] + ["token", "line"] * text)
        at = int(rng.integers(0, max(n, 1)))
        span = int(rng.integers(1, max(2, min(n - at, 64) + 1)))
        if kind == "flip" and n:
            data = data[:at] + bytes([data[at] ^ (1 << int(rng.integers(0, 8)))]) + data[at + 1 :]
        elif kind == "byte" and n:
            data = data[:at] + bytes([int(rng.choice([0, 0x7F, 0x80, 0xFF]))]) + data[at + 1 :]
        elif kind == "truncate":
            data = data[:at]
        elif kind == "delete":
            data = data[:at] + data[at + span :]
        elif kind == "duplicate":
            data = data[: at + span] + data[at : at + span] * int(rng.integers(1, 4)) + data[at + span :]
        elif kind == "insert":
            data = data[:at] + rng.bytes(span) + data[at:]
        elif kind == "token":
            tokens = list(re.finditer(rb"-?\d+(\.\d+)?(e-?\d+)?|[A-Za-z_]+|\"[^\"\n]*\"", data))
            if tokens:
                token = tokens[int(rng.integers(0, len(tokens)))]
                data = data[: token.start()] + EXTREMES[int(rng.integers(0, len(EXTREMES)))] + data[token.end() :]
        elif kind == "line":
            lines = data.split(b"\n")
            k = int(rng.integers(0, len(lines)))
            lines[k : k + 1] = [lines[k]] * int(rng.integers(0, 3))  # deleted, kept or doubled
            data = b"\n".join(lines)
        done.append(f"{kind}@{at}")
    return data, "+".join(done)


def mutate_archive(data: bytes, rng: np.random.Generator) -> tuple[bytes, str]:
    """A checkpoint with one member's bytes mutated but the archive rewritten with valid checksums, so the mutation
    reaches torch's unpickler and the value checks rather than the checksum test."""
    source = zipfile.ZipFile(io.BytesIO(data))
    members = [m for m in source.infolist() if not m.filename.endswith("/")]
    target = members[int(rng.integers(0, len(members)))]
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as archive:
        for member in members:
            payload = source.read(member)
            if member is target:
                payload, _ = mutate(payload, rng, text=False)
            archive.writestr(member.filename, payload)
    return out.getvalue(), f"member {target.filename}"


def _small_bvh(tmp: Path) -> Path:
    """The shipped mocapbank clip cut to its first 4 frames."""
    text = (DATA / "bvh" / "test_mocapbank.bvh").read_text()
    header, motion = text.split("MOTION\n", 1)
    lines = motion.splitlines()
    path = tmp / "seed.bvh"
    path.write_text(header + "MOTION\nFrames: 4\n" + lines[1] + "\n" + "\n".join(lines[2:6]) + "\n")
    return path


def _small_checkpoint(tmp: Path) -> Path:
    """The shipped model's checkpoint with only two small weight tensors (the readers do not check shapes)."""
    content = load_checkpoint(default_model_path())
    content.pop("format"), content.pop("version")
    content["state_dict"] = dict(list(content["state_dict"].items())[:2])
    content["styles"] = dict(list(content["styles"].items())[:2])
    path = tmp / "seed.pt"
    save_checkpoint(path, content)
    return path


def _seeds(tmp: Path) -> dict[str, tuple[list[Path], Callable[[Path], object], bool]]:
    """For each reader: its valid seed files, the reader, and whether the files are text."""
    wavs = []
    tone = 0.3 * np.sin(2 * np.pi * 220 * np.arange(3200) / 16000)
    for subtype in ("PCM_16", "FLOAT", "PCM_24"):
        wavs.append(tmp / f"seed_{subtype}.wav")
        sf.write(wavs[-1], np.stack([tone, tone[::-1]], axis=1), 16000, subtype=subtype)
    (tmp / "voice.wav").write_bytes(ARCTIC[0].read_bytes())
    config = tmp / "seed_config.toml"
    config.write_text(CONFIG_TEXT)
    avatars = tmp / "seed_avatars.toml"
    avatars.write_text(
        'model = "default"\n[[avatar]]\nname = "a"\nwav = "voice.wav"\nloop = true\nseed = 3\n'
        'osc = "127.0.0.1:9000"\n[[avatar]]\nname = "b"\nmic = true\ndevice = 2\nroot = "locked"\n'
    )
    skeleton_map = Path(__file__).resolve().parents[1] / "configs" / "skeletons" / "humanoid.toml"
    return {
        "bvh": ([_small_bvh(tmp)], read_bvh, True),
        "wav": (wavs, load_audio, False),
        "config": ([config], load_config, True),
        "avatars": ([avatars], parse_avatars, True),
        "skeleton_map": ([skeleton_map], load_skeleton_map, True),
        "checkpoint": ([_small_checkpoint(tmp)], load_checkpoint, False),
    }


def _alarm(signum: int, frame: object) -> None:
    raise Hang(f"no answer within {CASE_TIMEOUT_S} s")


def test_mutated_files_load_or_raise_the_user_facing_error(tmp_path: Path) -> None:
    seeds = _seeds(tmp_path)
    for files, read, _ in seeds.values():  # every seed itself is valid
        for path in files:
            read(path)
    rng = np.random.default_rng(20261217)
    failures, outcomes = [], {"loaded": 0, "refused": 0}
    previous = signal.signal(signal.SIGALRM, _alarm)
    started = time.monotonic()
    try:
        for name, count in CASES.items():
            files, read, text = seeds[name]
            for case in range(count):
                seed = files[case % len(files)]
                data = seed.read_bytes()
                if name == "checkpoint" and case % 2:
                    data, what = mutate_archive(data, rng)
                else:
                    data, what = mutate(data, rng, text)
                path = tmp_path / f"{name}_{case:04d}{seed.suffix}"
                path.write_bytes(data)
                signal.setitimer(signal.ITIMER_REAL, CASE_TIMEOUT_S)
                try:
                    read(path)
                    outcomes["loaded"] += 1
                except GesturecastError:
                    outcomes["refused"] += 1
                except Exception as exc:  # noqa: BLE001 - exactly what the test looks for
                    failures.append(f"{path.name} ({what}): {type(exc).__name__}: {str(exc)[:200]}")
                    continue
                finally:
                    signal.setitimer(signal.ITIMER_REAL, 0)
                path.unlink()
    finally:
        signal.signal(signal.SIGALRM, previous)
    elapsed = time.monotonic() - started
    assert not failures, f"{len(failures)} of {sum(CASES.values())} mutants escaped as other exceptions:\n" + "\n".join(
        failures[:25]
    )
    assert outcomes["refused"] > sum(CASES.values()) / 4 and elapsed < 240, (outcomes, elapsed)


CLI_CASES = 8
CLI_BUDGET_S = 40.0


def test_mutated_files_through_the_real_cli(tmp_path: Path) -> None:
    """Mutated WAVs (generate), style clips (generate --style), configs (train) and checkpoints (styles) in real
    processes: exit 0, or exit 2 with exactly one stderr line and no traceback."""
    seeds = _seeds(tmp_path)
    rng = np.random.default_rng(7)
    started, ran = time.monotonic(), 0
    for case in range(CLI_CASES):
        if time.monotonic() - started > CLI_BUDGET_S:
            break
        kind = ("wav", "bvh", "config", "checkpoint")[case % 4]
        data, what = mutate(seeds[kind][0][0].read_bytes(), rng, seeds[kind][2])
        path = tmp_path / f"cli_{case}{seeds[kind][0][0].suffix}"
        path.write_bytes(data)
        out = tmp_path / f"cli_{case}_out.bvh"
        argv = {
            "wav": ["generate", "--wav", str(path), "--out", str(out)],
            "bvh": ["generate", "--wav", str(ARCTIC[0]), "--style", str(path), "--out", str(out)],
            "config": [
                "train",
                "--config",
                str(path),
                "--data",
                str(tmp_path / "no_data"),
                "--out",
                str(tmp_path / f"run_{case}"),
            ],
            "checkpoint": ["styles", "--model", str(path)],
        }[kind]
        done = subprocess.run(
            [sys.executable, "-m", "gesturecast.stream.cli", *argv], capture_output=True, text=True, timeout=120
        )
        ran += 1
        report = f"{path.name} ({what}): rc {done.returncode}\n{done.stderr[-1500:]}"
        assert "Traceback" not in done.stderr, report
        assert done.returncode in (0, 2), report
        if done.returncode == 2:
            assert len(done.stderr.strip().splitlines()) == 1 and "error:" in done.stderr, report
    assert ran >= 4, f"only {ran} CLI cases ran within {CLI_BUDGET_S} s"


def test_an_avatars_path_under_an_unknown_users_home_is_no_traceback(tmp_path: Path) -> None:
    """Found by the fuzzer: `~name/...` for a user that does not exist made Path.expanduser raise RuntimeError."""
    path = tmp_path / "avatars.toml"
    path.write_text('[[avatar]]\nname = "a"\nwav = "~no-such-user-gesturecast/voice.wav"\n')
    try:
        specs = parse_avatars(path)
    except GesturecastError as exc:
        assert "voice.wav" in str(exc)
    else:
        assert specs[0].wav == str(tmp_path / "~no-such-user-gesturecast" / "voice.wav")
