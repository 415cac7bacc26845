"""`gesturecast stream` end to end: parity with `generate`, real UDP receivers, recording after
SIGTERM, and one-line errors for bad input."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import soundfile as sf

from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.stream.cli import main
from gesturecast.stream.wire.osc_codec import decode_packet, iter_messages
from helpers.osc import UdpCollector


def _cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gesturecast.stream.cli", *args], capture_output=True, text=True, timeout=timeout
    )


def test_stream_matches_generate(data_dir, trained_run, tmp_path):
    model, wav = str(trained_run / "model.pt"), str(data_dir / "speech/arctic_a0007.wav")
    assert (
        main(
            [
                "stream",
                "--model",
                model,
                "--wav",
                wav,
                "--fast",
                "--record",
                str(tmp_path / "a.bvh"),
                "--seed",
                "1",
                "--root",
                "free",
            ]
        )
        == 0
    )
    assert main(["generate", "--model", model, "--wav", wav, "--out", str(tmp_path / "b.bvh"), "--seed", "1"]) == 0
    streamed, offline = read_bvh(tmp_path / "a.bvh"), read_bvh(tmp_path / "b.bvh")
    assert streamed.num_frames == offline.num_frames
    # tolerance: float32 summation order differs between step and sequence paths; BVH keeps 5-6 decimals
    np.testing.assert_allclose(streamed.world()[1], offline.world()[1], atol=1e-3)


def test_stream_never_leaves_signals_ignored(data_dir, trained_run, tmp_path):
    assert (
        main(
            [
                "stream",
                "--model",
                str(trained_run / "model.pt"),
                "--wav",
                str(data_dir / "speech/arctic_a0007.wav"),
                "--fast",
            ]
        )
        == 0
    )
    # an ignored SIGTERM would be inherited by every child process started later in this process
    assert signal.SIG_IGN not in (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM))


def test_temperature_streams_the_sample_generate_makes(data_dir, trained_run, tmp_path):
    model, wav = str(trained_run / "model.pt"), str(data_dir / "speech/arctic_a0007.wav")
    for seed in ("1", "2"):
        assert (
            main(
                [
                    "stream",
                    "--model",
                    model,
                    "--wav",
                    wav,
                    "--fast",
                    "--record",
                    str(tmp_path / f"s{seed}.bvh"),
                    "--seed",
                    seed,
                    "--temperature",
                    "1",
                    "--root",
                    "free",
                ]
            )
            == 0
        )
    assert (
        main(
            [
                "generate",
                "--model",
                model,
                "--wav",
                wav,
                "--out",
                str(tmp_path / "g.bvh"),
                "--seed",
                "1",
                "--variations",
                "2",
                "--temperature",
                "1",
            ]
        )
        == 0
    )
    sampled, other, offline = (read_bvh(tmp_path / name).world()[1] for name in ("s1.bvh", "s2.bvh", "g_01.bvh"))
    np.testing.assert_allclose(sampled, offline, atol=1e-3)  # the same sample of the style: seed 1, temperature 1
    assert np.abs(sampled - other).max() > 0.1  # another seed, another sample


def test_ten_seconds_over_real_udp(data_dir, trained_run, tmp_path):
    """Raw OSC and VMC from the CLI into real sockets, decoded independently of the publishers."""
    osc, vmc = UdpCollector(), UdpCollector()
    wav = tmp_path / "ten.wav"
    sentences = [sf.read(data_dir / "speech" / name) for name in ("arctic_a0007.wav", "arctic_a0009.wav") * 2]
    sr = sentences[0][1]
    sf.write(wav, np.concatenate([audio for audio, _ in sentences])[: 10 * sr], sr)
    done = _cli(
        "stream",
        "--model",
        str(trained_run / "model.pt"),
        "--wav",
        str(wav),
        "--fast",
        "--osc",
        f"127.0.0.1:{osc.port}",
        "--vmc",
        f"127.0.0.1:{vmc.port}",
    )
    assert done.returncode == 0, done.stderr
    osc_data, vmc_data = osc.wait_for(10**9, timeout=1.0), vmc.wait_for(10**9, timeout=0.2)
    assert max(len(d) for d in osc_data + vmc_data) <= 1400
    frames = [m for d in osc_data for m in iter_messages(decode_packet(d)) if m.address == "/gesturecast/frame"]
    indices = [m.args[0] for m in frames]
    assert abs(len(indices) - 300) <= 1 and indices == list(range(len(indices)))
    rotations = [m for d in osc_data for m in iter_messages(decode_packet(d)) if m.address == "/gesturecast/joints/rot"]
    quats = np.concatenate([np.asarray(m.args[3:], dtype=float).reshape(-1, 4) for m in rotations])
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-5)
    vmc_messages = [m for d in vmc_data for m in iter_messages(decode_packet(d))]
    times = [m.args[0] for m in vmc_messages if m.address == "/VMC/Ext/T"]
    assert abs(len(times) - 300) <= 1 and all(b > a for a, b in zip(times, times[1:]))
    assert sum(m.address == "/VMC/Ext/Root/Pos" for m in vmc_messages) == len(times)
    bones = {m.args[0] for m in vmc_messages if m.address == "/VMC/Ext/Bone/Pos"}
    assert {"Hips", "Spine", "Head", "LeftUpperArm", "RightHand"} <= bones


def test_sigterm_leaves_a_complete_recording(data_dir, trained_run, tmp_path):
    out = tmp_path / "rec.bvh"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gesturecast.stream.cli",
            "stream",
            "--model",
            str(trained_run / "model.pt"),
            "--wav",
            str(data_dir / "speech/arctic_a0007.wav"),
            "--loop",
            "--record",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not list(tmp_path.glob(".rec.bvh.*.tmp")):
        time.sleep(0.1)
    time.sleep(2.0)
    process.send_signal(signal.SIGTERM)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 0, stderr
    motion = read_bvh(out)
    assert motion.num_frames >= 30 and f"recorded {motion.num_frames} frames" in stdout
    assert not list(tmp_path.glob(".rec.bvh.*"))


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--osc", "localhost:notaport"], "notaport"),
        (["--vmc", "127.0.0.1:70000"], "70000"),
        (["--style", "no_such_style"], "no_such_style"),
        (["--style", "{foreignbvh}"], "test_mocapbank.bvh"),  # no shipped skeleton map covers it
        (["--wav", "{missing}"], "missing.wav"),
        (["--record", "{nofolder}/x.bvh"], "x.bvh"),
        (["--temperature", "-1"], "temperature"),
    ],
    ids=[
        "bad-port",
        "port-range",
        "unknown-style",
        "foreign-skeleton",
        "unreadable-wav",
        "unwritable-record",
        "negative-temperature",
    ],
)
def test_bad_input_is_one_line(data_dir, trained_run, tmp_path, capsys, extra, needle):
    values = {
        "foreignbvh": data_dir / "bvh/test_mocapbank.bvh",
        "missing": tmp_path / "missing.wav",
        "nofolder": tmp_path / "nofolder",
    }
    extra = [e.format(**values) for e in extra]
    argv = ["stream", "--model", str(trained_run / "model.pt"), "--fast"]
    if "--wav" not in extra:
        argv += ["--wav", str(data_dir / "speech/arctic_a0007.wav")]
    assert main(argv + extra) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err


def test_port_in_use_and_unknown_device(trained_run, data_dir, capsys):
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        argv = [
            "stream",
            "--model",
            str(trained_run / "model.pt"),
            "--wav",
            str(data_dir / "speech/arctic_a0007.wav"),
            "--fast",
            "--ws",
            f"127.0.0.1:{port}",
        ]
        assert main(argv) == 2
    assert "address in use" in capsys.readouterr().err
    assert main(["stream", "--model", str(trained_run / "model.pt"), "--mic", "--device", "no-such-mic"]) == 2
    err = capsys.readouterr().err.strip()
    # here there is no sound card, so the error names the missing devices; elsewhere, the unknown name
    assert len(err.splitlines()) == 1 and any(s in err for s in ("no-such-mic", "PortAudio", "no audio input")), err
