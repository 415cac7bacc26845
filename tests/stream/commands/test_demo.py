"""`gesturecast demo` on the shipped default model: it streams, serves the viewer, sends VMC and reports
when its first pose left; `gesturecast styles` lists the shipped styles."""

from __future__ import annotations

import re
import socket
import subprocess
import sys
import time
import urllib.request

from gesturecast.model.inference.pretrained import PretrainedModel, asset_path
from gesturecast.stream.wire.osc_codec import decode_packet, iter_messages
from helpers.osc import UdpCollector

SHIPPED_STYLES = {"neutral", "calm", "energetic", "orator", "tired"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_default_model_ships_with_named_styles_and_speech():
    model = PretrainedModel.load("default")
    assert SHIPPED_STYLES <= set(model.styles)
    assert asset_path("default.pt").stat().st_size <= 20 * 2**20
    import soundfile as sf

    assert sf.info(asset_path("demo_speech.wav")).duration >= 10.0
    out = subprocess.run(
        [sys.executable, "-m", "gesturecast.stream.cli", "styles"], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0 and all(name in out.stdout for name in SHIPPED_STYLES)


def test_demo_streams_serves_the_viewer_and_sends_vmc():
    vmc = UdpCollector()
    port = _free_port()
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gesturecast.stream.cli",
            "demo",
            "--duration",
            "10",
            "--ws",
            f"127.0.0.1:{port}",
            "--vmc",
            f"127.0.0.1:{vmc.port}",
            "--style",
            "energetic",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    page = None
    deadline = time.monotonic() + 30
    while page is None and time.monotonic() < deadline and process.poll() is None:
        try:
            page = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2).read().decode()
        except OSError:
            time.sleep(0.2)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 0, stderr
    assert page is not None and "<html" in page.lower()
    messages = [m for d in vmc.wait_for(10**9, timeout=0.5) for m in iter_messages(decode_packet(d))]
    frames = sum(m.address == "/VMC/Ext/T" for m in messages)
    assert 290 <= frames <= 310  # 10 s of real time at 30 fps
    # the launch-to-first-pose time is reported (its target is measured by `gesturecast bench`, not asserted here)
    assert re.search(r"first pose [0-9.]+ s after launch", stdout), stdout
