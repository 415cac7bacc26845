"""Speak a sentence with espeak-ng and drive the avatar with it the two ways an agent can: through a pipe into
`gesturecast stream --stdin`, or as PCM chunks sent in real time to the WebSocket server's /audio path.

    python scripts/speak_to_avatar.py stdin "Hello there" [-- --vmc]
    python scripts/speak_to_avatar.py ws "Hello there" [--repeat 5] [--chunk-ms 20] [-- --vmc]
    python scripts/speak_to_avatar.py ws "Hello there" --url ws://HOST:PORT/ [--token T]   (a stream already running)

`stdin` runs the pipe espeak-ng --stdout | gesturecast stream --stdin (a WAV stream: its header gives the format)
and prints the stream's summary. `ws` starts `gesturecast stream --ws --ws-audio` (unless given --url), speaks the
sentence --repeat times with --pause seconds of quiet between, and measures, for every pose frame driven by the
speech, the time from sending the audio chunk that completed the frame's audio to receiving the frame on the pose
stream (loopback, one clock). Which stream sample a chunk became is found by matching each frame's audio level
against the levels the sentence predicts (to a sample or so); p50/p99 over all frames are printed.
"""

from __future__ import annotations

import argparse
import asyncio
import io
import json
import shutil
import socket
import subprocess
import sys
import time

import numpy as np
import soundfile as sf

from gesturecast.model.features.audio_io import MODEL_SR, resample
from gesturecast.model.features.speech_features import SpeechFeatureConfig, pose_frame_index_scalar

#: Levels are compared down to this (dBFS); below it, silence and quantisation noise look alike.
LEVEL_FLOOR = -90.0


def speak(text: str) -> bytes:
    """espeak-ng's WAV stream for `text` (what a TTS program writes to its standard output)."""
    if shutil.which("espeak-ng") is None:
        sys.exit("espeak-ng is not installed (apt-get install espeak-ng)")
    return subprocess.run(["espeak-ng", "--stdout", text], check=True, capture_output=True).stdout


def via_stdin(text: str, model: str, extra: list[str]) -> int:
    """espeak-ng --stdout TEXT | gesturecast stream --stdin ...: a real pipe, as a shell would make it."""
    espeak = subprocess.Popen(["espeak-ng", "--stdout", text], stdout=subprocess.PIPE)
    argv = [sys.executable, "-m", "gesturecast.stream.cli", "stream", "--model", model, "--stdin", *extra]
    stream = subprocess.run(argv, stdin=espeak.stdout)
    espeak.stdout.close()
    espeak.wait()
    return stream.returncode


def _free_port() -> int:
    """A TCP port nothing listens on now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _start_stream(model: str, extra: list[str]) -> tuple[subprocess.Popen, str]:
    """`gesturecast stream --ws --ws-audio` on a free loopback port; returns it once it listens, and its URL."""
    port = _free_port()
    argv = [sys.executable, "-m", "gesturecast.stream.cli", "stream", "--model", model]
    argv += ["--ws", f"127.0.0.1:{port}", "--ws-audio", *extra]
    process = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    for line in process.stdout:
        print(line, end="")
        if line.startswith("audio"):
            return process, f"ws://127.0.0.1:{port}/"
    sys.exit(f"gesturecast stream ended before listening (exit code {process.wait()})")


def frame_ends(count: int) -> np.ndarray:
    """The 16 kHz sample each pose frame's audio ends at (the frame needs every sample before it)."""
    cfg = SpeechFeatureConfig(fps=30)
    return np.array([pose_frame_index_scalar(k, cfg)[1] * cfg.hop for k in range(count)], dtype=np.int64)


def align(levels: dict[int, float], ends: np.ndarray, speech16: np.ndarray) -> int:
    """The stream sample the utterance's first sample became: the offset whose predicted frame levels match the
    received ones best (least squares in dB), searched around the first frame that heard sound."""
    window = SpeechFeatureConfig(fps=30).n_fft
    onset = min(k for k, level in levels.items() if level > LEVEL_FLOOR)
    first_sound = int(np.argmax(np.abs(speech16) > 10 ** (LEVEL_FLOOR / 20)))
    padded = np.concatenate([np.zeros(window), speech16.astype(np.float64), np.zeros(window)])
    energy = np.concatenate([[0.0], np.cumsum(padded**2)])
    frames = np.array(sorted(k for k in levels if onset - 2 <= k < onset + 60))
    measured = np.maximum([levels[k] for k in frames], LEVEL_FLOOR)
    best, best_error = 0, np.inf
    for offset in range(int(ends[onset]) - window - first_sound, int(ends[onset]) - first_sound + 1):
        stop = np.clip(ends[frames] - offset + window, window, len(padded))
        mean_square = (energy[stop] - energy[stop - window]) / window
        predicted = np.maximum(10 * np.log10(np.maximum(mean_square, 1e-30)), LEVEL_FLOOR)
        error = float(np.sum((predicted - measured) ** 2))
        if error < best_error:
            best, best_error = offset, error
    return best


async def _speak_over_ws(url: str, token: str | None, wav: bytes, args: argparse.Namespace) -> np.ndarray:
    """Send the sentence --repeat times in real time while reading the pose stream; the latencies (ms)."""
    from websockets.asyncio.client import connect

    from gesturecast.stream.wire.ws_protocol import decode_frame

    samples, rate = sf.read(io.BytesIO(wav), dtype="int16")
    speech16 = resample(samples / 32768.0, rate, MODEL_SR)
    chunk = max(1, round(rate * args.chunk_ms / 1000))
    query = f"?token={token}" if token else ""
    received: dict[int, tuple[float, float]] = {}
    sends: list[list[float]] = []

    async def read_poses(poses) -> None:
        async for message in poses:
            if isinstance(message, bytes):
                frame = decode_frame(message)
                received[frame.index] = (time.monotonic(), frame.audio_level)

    async with connect(url + query, compression=None) as poses, connect(url + "audio" + query) as audio:
        await poses.recv()
        reader = asyncio.create_task(read_poses(poses))
        await audio.send(json.dumps({"type": "audio", "format": "s16le", "rate": int(rate), "channels": 1}))
        await audio.recv()
        for _ in range(args.repeat):
            await asyncio.sleep(args.pause)
            times: list[float] = []
            start = time.monotonic()
            for first in range(0, len(samples), chunk):
                times.append(time.monotonic())
                await audio.send(samples[first : first + chunk].tobytes())
                await asyncio.sleep(max(0.0, start + (first + chunk) / rate - time.monotonic()))
            sends.append(times)
        await asyncio.sleep(args.pause)
        reader.cancel()
    return _latencies(received, sends, speech16, rate, chunk, args.pause)


def _latencies(
    received: dict[int, tuple[float, float]],
    sends: list[list[float]],
    speech16: np.ndarray,
    rate: int,
    chunk: int,
    pause: float,
) -> np.ndarray:
    """Per frame of each utterance: receive time minus the send time of the chunk that completed its audio (ms)."""
    ends = frame_ends(max(received) + 1)
    out = []
    for times in sends:
        window = {k: level for k, (at, level) in received.items() if times[0] - pause / 2 <= at}
        window = {k: v for k, v in window.items() if received[k][0] <= times[-1] + pause / 2}
        offset = align(window, ends, speech16)
        for k in window:
            needed = ends[k] - offset  # 16 kHz samples of the utterance frame k needs
            if 0 < needed <= len(speech16):
                index = min(len(times) - 1, (int(np.ceil(needed * rate / MODEL_SR)) - 1) // chunk)
                out.append((received[k][0] - times[index]) * 1000.0)
    return np.array(out)


def via_ws(text: str, args: argparse.Namespace, extra: list[str]) -> int:
    """Start (or join) a stream, speak over WebSocket, print the chunk-to-pose latency."""
    wav = speak(text)
    process, url = (None, args.url) if args.url else _start_stream(args.model, extra)
    try:
        latencies = asyncio.run(_speak_over_ws(url, args.token, wav, args))
    finally:
        if process is not None:
            process.terminate()
            print(process.communicate(timeout=30)[0], end="")
    p50, p99 = np.percentile(latencies, [50, 99])
    print(
        f"audio chunk sent -> pose received over {len(latencies)} frames ({args.repeat} utterances, "
        f"{args.chunk_ms:g} ms chunks): p50 {p50:.1f} ms, p99 {p99:.1f} ms"
    )
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("path", choices=("stdin", "ws"), help="how the audio reaches the avatar")
    parser.add_argument("text", nargs="?", default="Hello there. I am a virtual agent, and I move as I speak.")
    parser.add_argument("--model", default="default")
    parser.add_argument("--url", help="ws: a running stream's WebSocket URL (default: start one)")
    parser.add_argument("--token", help="ws: the stream's token")
    parser.add_argument("--repeat", type=int, default=5, help="ws: utterances to send")
    parser.add_argument("--pause", type=float, default=1.0, help="ws: seconds of quiet before each utterance")
    parser.add_argument("--chunk-ms", type=float, default=20.0, help="ws: audio per message")
    argv = sys.argv[1:]
    extra = argv[argv.index("--") + 1 :] if "--" in argv else []
    args = parser.parse_args(argv[: argv.index("--")] if "--" in argv else argv)
    if args.path == "stdin":
        return via_stdin(args.text, args.model, extra)
    return via_ws(args.text, args, extra)


if __name__ == "__main__":
    sys.exit(main())
