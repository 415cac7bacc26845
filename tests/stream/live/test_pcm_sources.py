"""Audio from another program on standard input: a real pipe into `gesturecast stream --stdin` gives the poses of
`generate` on the same speech (raw PCM and a WAV stream), real-time reads keep pace and fill gaps with silence, a
full buffer holds the writer back, and bad input is one line with exit code 2."""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from gesturecast.model.features.audio_io import MODEL_SR, resample
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.stream.cli import main
from gesturecast.stream.live.pcm_sources import PcmFeed, PcmSource, StdinSource
from helpers.prerequisites import missing

SPEECH = "speech/arctic_a0007.wav"


def _pcm16(data_dir: Path) -> bytes:
    """The ARCTIC sentence (16 kHz mono int16) as raw s16le bytes."""
    samples, rate = sf.read(data_dir / SPEECH, dtype="int16")
    assert rate == MODEL_SR and samples.ndim == 1
    return samples.astype("<i2").tobytes()


def _pipe_into_stream(payload: bytes, extra: list[str], out: Path, chunk: int = 3000) -> subprocess.CompletedProcess:
    """`gesturecast stream --stdin --fast --record OUT` in its own process, fed `payload` through a real pipe in
    chunks (as a TTS program writes), then end of input."""
    argv = [sys.executable, "-m", "gesturecast.stream.cli", "stream", "--model", "default", "--stdin", "--fast"]
    argv += ["--seed", "1", "--root", "free", "--record", str(out), *extra]
    with open(out.with_suffix(".out"), "w+b") as stdout, open(out.with_suffix(".err"), "w+b") as stderr:
        process = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=stdout, stderr=stderr)
        for start in range(0, len(payload), chunk):
            process.stdin.write(payload[start : start + chunk])
            process.stdin.flush()
        process.stdin.close()
        process.wait(timeout=300)
        stdout.seek(0), stderr.seek(0)
        return subprocess.CompletedProcess(argv, process.returncode, stdout.read().decode(), stderr.read().decode())


@pytest.fixture(scope="module")
def offline(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> np.ndarray:
    """World joint positions of `generate` on the ARCTIC sentence (seed 1), as the WAV replay tests compare."""
    out = tmp_path_factory.mktemp("offline") / "generated.bvh"
    argv = ["generate", "--model", "default", "--wav", str(data_dir / SPEECH), "--out", str(out), "--seed", "1"]
    assert main(argv) == 0
    return read_bvh(out).world()[1]


@pytest.mark.parametrize("as_wav", [False, True], ids=["raw-s16le", "wav-stream"])
def test_a_real_pipe_gives_the_poses_of_generate(data_dir, tmp_path, offline, as_wav):
    raw = _pcm16(data_dir)
    payload = (data_dir / SPEECH).read_bytes() if as_wav else raw
    extra = [] if as_wav else ["--rate", "16000", "--format", "s16le"]
    done = _pipe_into_stream(payload, extra, tmp_path / "piped.bvh")
    assert done.returncode == 0, done.stderr
    assert "recorded" in done.stdout
    streamed = read_bvh(tmp_path / "piped.bvh").world()[1]
    assert streamed.shape == offline.shape
    # tolerance: float32 summation order differs between step and sequence paths; BVH keeps 5-6 decimals
    np.testing.assert_allclose(streamed, offline, atol=1e-3)


def test_espeak_ng_piped_in_gives_the_poses_of_generate_on_its_wav(tmp_path):
    if shutil.which("espeak-ng") is None:
        missing("espeak-ng is not installed, so no TTS program can write to the pipe")
    text = "Hello there, I am an agent speaking through a pipe."
    wav = tmp_path / "spoken.wav"
    wav.write_bytes(subprocess.run(["espeak-ng", "--stdout", text], check=True, capture_output=True).stdout)
    espeak = subprocess.Popen(["espeak-ng", "--stdout", text], stdout=subprocess.PIPE)
    argv = [sys.executable, "-m", "gesturecast.stream.cli", "stream", "--model", "default", "--stdin", "--fast"]
    argv += [
        "--rate",
        "22050",
        "--format",
        "s16le",
        "--seed",
        "1",
        "--root",
        "free",
        "--record",
        str(tmp_path / "a.bvh"),
    ]
    done = subprocess.run(argv, stdin=espeak.stdout, capture_output=True, text=True, timeout=300)
    espeak.stdout.close()
    assert espeak.wait() == 0 and done.returncode == 0, done.stderr
    generate = ["generate", "--model", "default", "--wav", str(wav), "--out", str(tmp_path / "b.bvh"), "--seed", "1"]
    assert main(generate) == 0
    streamed, offline = read_bvh(tmp_path / "a.bvh").world()[1], read_bvh(tmp_path / "b.bvh").world()[1]
    assert streamed.shape == offline.shape
    # the 22050 Hz speech is resampled chunk by chunk here and whole there (soxr HQ both): the same poses
    np.testing.assert_allclose(streamed, offline, atol=1e-3)


def test_stereo_float_at_48k_is_resampled_as_a_file_loaded_whole(data_dir):
    mono = sf.read(data_dir / SPEECH, dtype="float32")[0][:MODEL_SR]
    at48 = resample(mono, MODEL_SR, 48000).astype(np.float32)
    stereo = np.stack([at48, at48], axis=1).astype("<f4").tobytes()
    with StdinSource(io.BytesIO(stereo), encoding="f32le", rate=48000, channels=2, realtime=False) as source:
        blocks = []
        while not source.ended:
            block = source.read(timeout=1.0)
            if block is not None:
                blocks.append(block.samples)
    np.testing.assert_allclose(np.concatenate(blocks), resample(at48, 48000), atol=1e-6)


def test_real_time_reads_keep_pace_with_the_clock(data_dir):
    raw = _pcm16(data_dir)[: 2 * MODEL_SR]  # one second of int16 samples
    read_end, write_end = os.pipe()
    with os.fdopen(read_end, "rb") as reader, os.fdopen(write_end, "wb") as writer:
        writer.write(raw[:4])
        writer.flush()
        threading.Thread(target=lambda: (writer.write(raw[4:]), writer.close()), daemon=True).start()
        source = StdinSource(reader, rate=MODEL_SR, realtime=True, jitter_s=0.0)
        start, samples, ends = time.monotonic(), 0, []
        while not source.ended and time.monotonic() - start < 5:
            block = source.read(timeout=0.1)
            if block is not None:
                samples += len(block.samples)
                ends.append((time.monotonic(), block.arrival_time, block.end_sample))
        source.close()
    assert samples == MODEL_SR and source.silence_samples == 0
    elapsed = ends[-1][0] - start
    assert 0.9 <= elapsed <= 1.5, elapsed  # paced to real time, not as fast as the pipe delivers
    t0 = ends[0][1] - ends[0][2] / MODEL_SR
    assert all(abs(arrival - (t0 + end / MODEL_SR)) < 1e-9 for _, arrival, end in ends)  # stamped on the clock


def test_a_gap_is_silence_and_audio_resumes_after_the_jitter():
    feed = PcmFeed(1.0)
    source = PcmSource(feed, realtime=True, start_on_data=False, jitter_s=0.05)
    tone = (0.5 * np.sin(np.arange(1600) * 0.2)).astype(np.float32)[:, None]
    blocks = [source.read(timeout=0.1) for _ in range(10)]  # 100 ms with no producer: silence, on time
    assert all(b is not None and not b.samples.any() for b in blocks)
    feed.begin(MODEL_SR)
    feed.write(tone)
    arrived = time.monotonic()
    heard_at = None
    while heard_at is None and time.monotonic() - arrived < 1:
        block = source.read(timeout=0.1)
        if block is not None and block.samples.any():
            heard_at = time.monotonic()
    assert heard_at is not None and 0.04 <= heard_at - arrived <= 0.2  # played after the jitter delay
    for _ in range(20):
        source.read(timeout=0.1)
    assert source.underruns == 1 and not feed.available()  # ran out into silence; the stream goes on
    assert not source.ended
    source.close()
    assert source.ended and source.read(timeout=0.1) is None


def test_a_full_feed_holds_the_writer_back_and_never_drops():
    feed = PcmFeed(0.5)
    feed.begin(MODEL_SR)
    chunk = np.ones((1600, 1), dtype=np.float32)
    written = 0
    while feed.room_for(len(chunk), MODEL_SR):
        feed.write(chunk)
        written += len(chunk)
    assert written < feed.capacity and not feed.wait_for_room(len(chunk), MODEL_SR, timeout=0.05)
    samples, _ = feed.take(3200)
    assert len(samples) == 3200 and feed.room_for(len(chunk), MODEL_SR) and feed.dropped == 0


def _run_with_stdin(monkeypatch, payload: bytes, argv: list[str]) -> int:
    """`gesturecast ARGV` in this process with `payload` as standard input."""
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(payload)))
    return main(argv)


@pytest.mark.parametrize(
    "payload, extra, needle",
    [
        ("raw", [], "--rate"),
        ("empty", ["--rate", "16000"], "ended before any audio"),
        ("wav", ["--rate", "22050"], "WAV header says s16le 16000 Hz"),
        ("nan", ["--rate", "16000", "--format", "f32le"], "NaN"),
        ("raw", ["--rate", "100"], "rate must be"),
        ("wav8", [], "8-bit"),
    ],
    ids=["raw-without-rate", "empty", "header-disagrees", "nan-mid-stream", "absurd-rate", "8-bit-wav"],
)
def test_bad_stdin_is_one_line(monkeypatch, capsys, data_dir, tmp_path, payload, extra, needle):
    sf.write(tmp_path / "u8.wav", np.zeros(1600), MODEL_SR, subtype="PCM_U8")
    nan = np.zeros(8000, dtype="<f4")
    nan[6000] = np.nan
    payloads = {
        "raw": _pcm16(data_dir),
        "empty": b"",
        "wav": (data_dir / SPEECH).read_bytes(),
        "nan": nan.tobytes(),
        "wav8": (tmp_path / "u8.wav").read_bytes(),
    }
    argv = ["stream", "--model", "default", "--stdin", "--fast", *extra]
    assert _run_with_stdin(monkeypatch, payloads[payload], argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err and "--stdin" in err, err


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--wav", SPEECH, "--rate", "16000"], "give --stdin too"),
        (["--mic", "--jitter-ms", "10"], "--jitter-ms"),
        (["--ws-audio"], "give --ws"),
        (["--stdin", "--rate", "16000", "--jitter-ms", "5000"], "--jitter-ms must be"),
    ],
    ids=["rate-without-stdin", "jitter-without-pcm", "ws-audio-without-ws", "jitter-range"],
)
def test_pcm_flags_out_of_place_are_one_line(monkeypatch, capsys, data_dir, argv, needle):
    argv = [str(data_dir / a) if a == SPEECH else a for a in argv]
    assert _run_with_stdin(monkeypatch, _pcm16(data_dir)[:3200], ["stream", "--model", "default", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
