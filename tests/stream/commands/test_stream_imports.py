"""What a stream's launch imports: the whole `gesturecast stream` command on the numpy backend (OSC, VMC, WebSocket,
face and fingers on) never loads scipy.signal, pyloudnorm or librosa's modules, each of which cost a large part of
the launch before they were left to the offline tools."""

from __future__ import annotations

import json
import subprocess
import sys

from helpers.browser import free_port
from helpers.data import ARCTIC

OFFLINE_ONLY = ("scipy.signal", "pyloudnorm", "librosa.filters", "librosa.core")

CHILD = f"""
import json, sys
from gesturecast.stream.cli import main
code = main(sys.argv[1:])
print(json.dumps({{"code": code, "loaded": [m for m in {OFFLINE_ONLY!r} if m in sys.modules]}}))
"""


def test_a_numpy_stream_launches_without_the_offline_modules() -> None:
    args = ["stream", "--wav", str(ARCTIC[0]), "--fast", "--osc", "127.0.0.1:9", "--vmc", "127.0.0.1:9"]
    args += ["--ws", f"127.0.0.1:{free_port()}"]
    result = subprocess.run([sys.executable, "-c", CHILD, *args], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert report["code"] == 0, result.stderr[-2000:]
    assert report["loaded"] == []
