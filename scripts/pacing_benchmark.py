"""Real-time pacing of `gesturecast stream`: replays a WAV in real time for N seconds to a local UDP
socket and prints the frame rate and the send-interval jitter (|interval − 1/30 s|) p50/p99, measured on
arrival of each frame's /gesturecast/frame datagram over loopback.

    python scripts/pacing_benchmark.py --model default [--wav W] [--seconds 20]
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import time

import numpy as np

from gesturecast.model.inference.pretrained import asset_path
from gesturecast.stream.wire.osc_codec import decode_packet, iter_messages


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", default="default")
    parser.add_argument("--wav", default=str(asset_path("demo_speech.wav")))
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.5)
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gesturecast.stream.cli",
            "stream",
            "--model",
            args.model,
            "--wav",
            args.wav,
            "--loop",
            "--duration",
            str(args.seconds),
            "--osc",
            f"127.0.0.1:{sock.getsockname()[1]}",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    arrivals: list[float] = []
    deadline = time.monotonic() + args.seconds + 60
    while process.poll() is None and time.monotonic() < deadline:
        try:
            data = sock.recv(65536)
        except TimeoutError:
            continue
        now = time.monotonic()
        if any(m.address == "/gesturecast/frame" for m in iter_messages(decode_packet(data))):
            arrivals.append(now)
    process.wait(timeout=60)
    intervals = np.diff(arrivals)
    jitter_ms = np.abs(intervals - 1 / 30) * 1000
    span = arrivals[-1] - arrivals[0]
    print(f"frames {len(arrivals)} over {span:.2f} s = {(len(arrivals) - 1) / span:.2f} fps")
    print(
        f"send-interval jitter p50 {np.percentile(jitter_ms, 50):.2f} ms, p99 {np.percentile(jitter_ms, 99):.2f} ms, "
        f"max {jitter_ms.max():.2f} ms"
    )


if __name__ == "__main__":
    main()
