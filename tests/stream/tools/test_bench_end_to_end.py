"""`gesturecast bench --skeleton zeggs --quick`: the whole stream command on a ZEGGS-shaped model, with and without
the recorder, and the recorder alone, made without the ZEGGS data."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

from gesturecast.stream.tools.bench.end_to_end import VARIANTS


def test_the_end_to_end_bench_runs_on_a_zeggs_shaped_model(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "gesturecast.stream.cli",
            "bench",
            "--skeleton",
            "zeggs",
            "--config",
            "small",
            "--quick",
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(out.read_text())
    assert (report["model"]["joints"], report["model"]["full_joints"]) == (24, 75)
    for run in VARIANTS:
        assert report[run]["frames"] == 121 and report[run]["command_fps"] > 0 and report[run]["audio_s"] == 4.0
    assert report["recorder"]["frames"] == 121 and 0 < report["recorder"]["amortised_ms"] < 50
    for *_, label in VARIANTS.values():  # one row of four figures each
        assert re.search(rf"^  {re.escape(label)} +[\d.]+ +[\d.]+ +[\d.]+ +[\d.]+$", done.stdout, re.M), label
    assert "whole command" in done.stdout and "recorder alone, ms per frame" in done.stdout


def test_wav_without_skeleton_is_refused_in_one_line() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "gesturecast.stream.cli", "bench", "--wav", "x.wav"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2 and "--wav is for the end-to-end run of --skeleton" in done.stderr
    assert "Traceback" not in done.stderr
