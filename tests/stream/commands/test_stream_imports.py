"""What a stream's launch imports: the whole `gesturecast stream` command on the numpy backend (OSC, VMC, WebSocket,
face and fingers on, a named style or a BVH style clip, fp32 or int8) never loads torch, scipy or librosa's and
pyloudnorm's modules, each of which cost a large part of the launch before the live path was written without them; the
torch backend does load torch (so the check sees it when it is there)."""

from __future__ import annotations

import json
import subprocess
import sys

from helpers.browser import free_port
from helpers.data import ARCTIC, DATA

NOT_LIVE = ("torch", "scipy.fft", "scipy.signal", "pyloudnorm", "librosa.filters", "librosa.core")

CHILD = f"""
import json, sys
from gesturecast.stream.cli import main
code = main(sys.argv[1:])
print(json.dumps({{"code": code, "loaded": [m for m in {NOT_LIVE!r} if m in sys.modules]}}))
"""


def _loaded(*flags: str) -> list[str]:
    """The NOT_LIVE modules a whole `stream` run of the first ARCTIC sentence loaded, with `flags` added."""
    args = ["stream", "--wav", str(ARCTIC[0]), "--fast", "--osc", "127.0.0.1:9", "--vmc", "127.0.0.1:9"]
    args += ["--ws", f"127.0.0.1:{free_port()}", *flags]
    result = subprocess.run([sys.executable, "-c", CHILD, *args], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert report["code"] == 0, result.stderr[-2000:]
    return report["loaded"]


def test_a_numpy_stream_launches_without_torch_or_the_offline_modules() -> None:
    assert _loaded() == []


def test_a_style_clip_is_encoded_without_torch_too() -> None:
    assert _loaded("--style", str(DATA / "bvh" / "test_freebvh.bvh")) == []


def test_an_int8_stream_launches_without_torch_too() -> None:
    assert _loaded("--precision", "int8") == []


def test_the_torch_backend_loads_torch() -> None:
    assert "torch" in _loaded("--backend", "torch")
