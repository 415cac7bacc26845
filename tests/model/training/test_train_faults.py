"""Training and preparation under faults, in real processes: a full disk while saving a checkpoint is one line, a
torn last metrics line does not stop --resume, SIGTERM while saving finishes the checkpoint and leaves nothing
temporary, and SIGTERM on `prepare` ends its worker processes and removes its temporary folder."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from gesturecast.model.core.errors import InputFileError
from gesturecast.model.nets.checkpoint import load_checkpoint
from gesturecast.model.nets.config import load_config
from gesturecast.model.training.train import train, with_overrides
from helpers.corpus import TAKE

CLI = [sys.executable, "-m", "gesturecast.stream.cli"]
#: A child that sends itself signal argv[1] when torch starts writing the run's first last.pt (its second torch.save).
SIGNAL_ON_SECOND_SAVE = """
import os, sys, torch
from gesturecast.stream.cli import main
original, calls = torch.save, []
def save(*args, **kwargs):
    calls.append(1)
    if len(calls) == 2:
        os.kill(os.getpid(), int(sys.argv[1]))
    return original(*args, **kwargs)
torch.save = save
sys.exit(main(sys.argv[2:]))
"""


@pytest.fixture
def spawn() -> Iterator[Callable[..., subprocess.Popen]]:
    """Start CLI processes in their own process group, and kill whatever is left of each group at teardown (a
    failed assertion must not leave a prepare or train run, or its workers, behind)."""
    started: list[subprocess.Popen] = []

    def start(argv: list[str], **options: object) -> subprocess.Popen:
        process = subprocess.Popen(argv, start_new_session=True, **options)
        started.append(process)
        return process

    yield start
    for process in started:
        try:
            os.killpg(process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        process.wait()


def _train_argv(data: Path, run: Path, steps: int, *extra: str) -> list[str]:
    return [
        "train",
        "--config",
        "small",
        "--data",
        str(data),
        "--out",
        str(run),
        "--max-steps",
        str(steps),
        "--batch",
        "4",
        "--threads",
        "1",
        "--log-every",
        "1",
        "--checkpoint-every",
        "1",
        *extra,
    ]


def _leftovers(run: Path) -> list[str]:
    return sorted(p.name for p in run.iterdir() if p.name.startswith("."))


def test_a_full_disk_while_saving_a_checkpoint_is_one_line(prepared_take: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # fail the write (EFBIG, as ENOSPC on a full disk)
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))

    done = subprocess.run(
        CLI + _train_argv(prepared_take, run, 2), capture_output=True, text=True, timeout=300, preexec_fn=limit
    )
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert done.stderr.strip() == f"gesturecast train: error: {run / 'model.pt'}: File too large"
    assert _leftovers(run) == [] and not (run / "model.pt").exists()


def test_resume_drops_a_torn_last_metrics_line(prepared_take: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    cfg = with_overrides(load_config("small"), batch=4, log_every=1, checkpoint_every=1)
    train(cfg, prepared_take, run, max_steps=2)
    with open(run / "metrics.jsonl", "a") as handle:
        handle.write('{"step": 3, "loss": 0.12')  # a full disk cut this line short
    train(cfg, prepared_take, run, max_steps=3, resume=True)
    assert [json.loads(line)["step"] for line in (run / "metrics.jsonl").read_text().splitlines()] == [1, 2, 3]
    lines = (run / "metrics.jsonl").read_text().splitlines()
    (run / "metrics.jsonl").write_text("\n".join([lines[0], "garbage", lines[1]]) + "\n")
    with pytest.raises(InputFileError, match=r"metrics.jsonl:2: not a metrics line"):
        train(cfg, prepared_take, run, max_steps=3, resume=True)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["sigterm", "sigint"])
def test_a_signal_while_saving_finishes_the_checkpoint(prepared_take: Path, tmp_path: Path, signum: int) -> None:
    """The signal arrives while the first last.pt is written: it is finished, nothing temporary stays, exit 130, and
    --resume continues from it."""
    run = tmp_path / "run"
    done = subprocess.run(
        [sys.executable, "-c", SIGNAL_ON_SECOND_SAVE, str(int(signum)), *_train_argv(prepared_take, run, 5)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 130, done.stderr
    assert "Traceback" not in done.stderr
    assert f"stopped (--resume continues from {run / 'last.pt'})" in done.stderr
    assert _leftovers(run) == []
    assert load_checkpoint(run / "last.pt")["training"]["step"] == 1
    resumed = subprocess.run(
        CLI + _train_argv(prepared_take, run, 2, "--resume"), capture_output=True, text=True, timeout=300
    )
    assert resumed.returncode == 0, resumed.stderr
    assert load_checkpoint(run / "last.pt")["training"]["step"] == 2


def test_sigterm_mid_training_stops_cleanly(
    prepared_take: Path, tmp_path: Path, spawn: Callable[..., subprocess.Popen]
) -> None:
    run = tmp_path / "run"
    process = spawn(
        CLI + _train_argv(prepared_take, run, 100_000), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None and not (run / "last.pt").exists():
        time.sleep(0.05)
    time.sleep(0.5)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130 and "Traceback" not in stderr, stderr
    assert _leftovers(run) == [] and load_checkpoint(run / "last.pt")["training"]["step"] >= 1


def test_a_run_stopped_before_its_first_checkpoint_can_start_again(prepared_take: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.jsonl").write_text('{"step": 1, "loss": 1.0}\n')
    resumed = subprocess.run(
        CLI + _train_argv(prepared_take, run, 1, "--resume"), capture_output=True, text=True, timeout=300
    )
    assert resumed.returncode == 2 and "Traceback" not in resumed.stderr
    assert "stopped before its first checkpoint (start it again without --resume)" in resumed.stderr
    again = subprocess.run(CLI + _train_argv(prepared_take, run, 1), capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert load_checkpoint(run / "last.pt")["training"]["step"] == 1


def _children(pid: int) -> list[int]:
    """The child processes of `pid`, whichever of its threads started them."""
    children: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            children += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            continue
    return children


def _alive(pid: int) -> bool:
    """Whether `pid` exists and is not a zombie."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


@pytest.mark.parametrize("when", ["workers-started", "writing"])
def test_sigterm_on_prepare_ends_the_workers_and_removes_the_temporary_folder(
    synth_take: Path, tmp_path: Path, when: str, spawn: Callable[..., subprocess.Popen]
) -> None:
    if not Path("/proc/self/task").is_dir():
        pytest.skip(reason="finding the worker processes needs Linux /proc")
    src = tmp_path / "src"
    src.mkdir()
    for k in range(6):
        for suffix in (".bvh", ".wav", ".json"):
            (src / f"take{k}{suffix}").symlink_to(synth_take / f"{TAKE}{suffix}")
    out = tmp_path / "prepared"
    process = spawn(
        CLI
        + [
            "prepare",
            str(src),
            "--format",
            "folder",
            "--out",
            str(out),
            "--workers",
            "2",
            "--config",
            "default",
            "--mirror",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    workers: list[int] = []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:
        workers = sorted(set(workers) | set(_children(process.pid)))
        ready = len(workers) >= 2 if when == "workers-started" else any(tmp_path.glob(".prepared.*"))
        if ready:
            break
        time.sleep(0.005)
    assert process.poll() is None, "prepare ended before the signal could be sent"
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert len(workers) == 2 and not any(_alive(pid) for pid in workers)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["src"]
