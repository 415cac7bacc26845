"""Load and endurance, the short versions of scripts/load_test.py (200 + 20 clients, 60 s) and
scripts/long_run.py (one hour of audio) that run with the suite: 50 reading + 5 never-reading WebSocket
clients for 8 s, and two minutes of looped audio through every publisher."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from helpers.data import write_real_speech

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"
sys.path.insert(0, str(SCRIPTS))  # the scripts are not a package; spawned reader processes inherit sys.path

import load_test  # noqa: E402
import long_run  # noqa: E402


def test_fifty_readers_and_five_stuck_clients_each_reader_gets_99_percent() -> None:
    report = load_test.run_load(clients=50, stuck=5, seconds=8.0, fps=30.0, processes=1)
    print(report.text())
    assert report.published == 240 and len(report.received) == 50
    assert report.worst_fraction >= load_test.REQUIRED_FRACTION, report.text()
    assert report.stuck_still_connected == 5 and min(report.stuck_skipped) > 0  # they fell behind, got skipped
    assert report.stuck_max_buffered <= 64 * 1024 + report.frame_bytes + 64  # and cost at most one buffer each


def test_two_minutes_of_looped_audio_through_every_publisher(trained_run: Path, tmp_path: Path) -> None:
    import torch

    torch.set_num_threads(1)
    record = tmp_path / "long.bvh"
    wav = write_real_speech(tmp_path / "speech.wav", 68.8, lead=2.5)  # looped: it ends mid-sentence
    report = long_run.run_long(
        str(trained_run / "model.pt"), str(wav), seconds=120.0, root="anchored", record=str(record)
    )
    print(report.text())
    assert report.nan_frames == 0
    assert report.frames >= 3600 and report.index_gaps == 0 and report.dropped == 0
    assert set(report.published) == {"OscPublisher", "VmcPublisher", "WebSocketServer"}
    assert report.rss_growth_mb <= long_run.MAX_RSS_GROWTH_MB
    assert report.root_max_m <= long_run.ANCHOR_RADIUS_M + 1e-6
    assert report.recording_frames == report.frames
    assert report.received["OSC frames"] > 0.95 * report.frames  # loopback UDP: the receiver may lose a few
    assert report.received["VMC datagrams"] > 0 and report.received["WebSocket frames"] > 0
    controls = report.controls
    assert controls["dropped"] == 0 and controls["applied"] + controls["ignored"] <= controls["sent"]
    assert controls["ignored"] >= 1 and controls["applied"] >= 1  # the unknown style was ignored, not fatal
    assert report.passed(), report.text()


@pytest.mark.parametrize("growth, ok", [(5.0, True), (25.0, False)])
def test_long_run_report_judges_rss_growth_after_warm_up(growth: float, ok: bool) -> None:
    report = long_run.LongRunReport(
        audio_seconds=100.0,
        wall_seconds=10.0,
        frames=3001,
        expected_frames=3000,
        index_gaps=0,
        nan_frames=0,
        root_max_m=0.1,
        root_mode="anchored",
        rss=[(0.0, 100.0), (5.0, 180.0), (10.0, 200.0), (100.0, 200.0 + growth)],
        published={"OscPublisher": 3001},
        received={},
        controls={"dropped": 0},
        latency_p99_ms=5.0,
    )
    assert report.rss_growth_mb == pytest.approx(growth)  # measured from 10% of the run, not from the start
    assert report.passed() is ok
