"""The viewer's fingers in the system's headless Chromium, against a live `gesturecast stream` of the shipped model
replaying real speech: the page asks for the fingers, and a dropped VRM (1.0 and 0.x, with all 30 finger bones)
has every normalized finger bone set to the streamed rotation of the frame it shows, while the proximal bones
turn over the sentence (a stream without fingers leaves them at rest: test_viewer_vrm.py)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from vrm_builder import FINGERED_AVATAR, build_vrm, vrm_name

from gesturecast.stream.wire.frame import FINGER_BONES
from helpers.browser import Browser, StreamProcess, free_port

SAMPLES = 90  # distinct frames recorded per avatar (3 s of the stream: about one pass of the file)
MIN_TURN_DEGREES = 5.0
PROXIMALS = tuple(name for name in FINGER_BONES if name.endswith("Proximal"))
# VRM 0.x models face -Z: the viewer turns a rotation (x, y, z, w) into (-x, y, -z, w) for them.
VRM0_FLIP = np.array([-1.0, 1.0, -1.0, 1.0])

# Installed in the page once an avatar is loaded: for each new frame the avatar is posed as, its time, its streamed
# finger rotations (w, x, y, z) and the avatar's normalized finger bones (x, y, z, w), in hello.fingers order.
RECORDER = """
(() => {
  const preview = window.__gesturecast.overlays[0];
  const bones = %(bones)s;
  const samples = [];
  let seen = null;
  const timer = setInterval(() => {
    if (preview.frame === seen || preview.frame === null) return;
    seen = preview.frame;
    samples.push({
      time: seen.time,
      streamed: Array.from(seen.fingerRotations),
      avatar: bones.map((name) => preview.normalizedQuaternion(name)),
    });
  }, 5);
  window.__fingerSamples = { samples, stop: () => clearInterval(timer) };
  return true;
})()
"""


@pytest.fixture(scope="module")
def live(data_dir: Path) -> Iterator[int]:
    """`gesturecast stream --model default --wav arctic_a0007 --loop --ws` (fingers on: the default) on a free
    port; yields the port."""
    port = free_port()
    server = StreamProcess(Path("default"), data_dir / "speech" / "arctic_a0007.wav", port)
    try:
        yield port
    finally:
        server.stop()


def record(browser: Browser) -> list[dict[str, Any]]:
    """SAMPLES samples of the recorder above."""
    browser.js(RECORDER % {"bones": [vrm_name(name, "1.0") for name in FINGER_BONES]})
    browser.wait_for(f"window.__fingerSamples.samples.length >= {SAMPLES}", timeout=SAMPLES / 5 + 20)
    return browser.js("(() => { window.__fingerSamples.stop(); return window.__fingerSamples.samples; })()")


def turn_degrees(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angles (degrees) of the rotations between unit quaternions a and b (..., 4)."""
    dots = np.abs(np.sum(a * b, axis=-1))
    return np.degrees(2.0 * np.arccos(np.clip(dots, 0.0, 1.0)))


def test_viewer_drives_the_avatars_fingers_from_the_stream(live: int, browser: Browser, tmp_path: Path) -> None:
    browser.open(f"http://127.0.0.1:{live}/")
    browser.wait_for("window.__gesturecast && window.__gesturecast.state.frame !== null", timeout=60)
    assert browser.js("window.__gesturecast.state.hello.fingers") == list(FINGER_BONES), "no fingers asked for"
    assert browser.js("window.__gesturecast.state.frame.fingerRotations.length") == 4 * len(FINGER_BONES)
    proximal = [FINGER_BONES.index(name) for name in PROXIMALS]
    for version, label in (("1.0", "VRM 1.0"), ("0.0", "VRM 0.x")):
        path = tmp_path / f"fingers-{version}.vrm"
        path.write_bytes(build_vrm(version, FINGERED_AVATAR, meshes=True))
        browser.call("set_files", selector="#vrm-file", path=str(path))
        status = browser.wait_for(
            f"(t => t.startsWith({path.name + ':'!r}) && t)(document.getElementById('vrm-status').textContent)",
            timeout=30,
        )
        assert label in status, status
        driven = browser.js("window.__gesturecast.overlays[0].targets.filter((t) => t.finger >= 0).length")
        assert driven == len(FINGER_BONES), f"{label}: {driven} finger bones driven"
        samples = record(browser)
        streamed = np.array([s["streamed"] for s in samples]).reshape(len(samples), -1, 4)
        streamed_xyzw = streamed[..., [1, 2, 3, 0]] * (VRM0_FLIP if version == "0.0" else 1.0)
        avatar = np.array([s["avatar"] for s in samples], dtype=float)
        off = turn_degrees(avatar, streamed_xyzw)
        assert off.max() < 0.05, f"{label}: a finger bone is {off.max():.3f} degrees off its streamed rotation"
        turns = turn_degrees(avatar[:, None, proximal], avatar[None, :, proximal]).max(axis=(0, 1))
        assert turns.max() >= MIN_TURN_DEGREES, (
            f"{label}: the proximal bones hardly turn: {dict(zip(PROXIMALS, turns))}"
        )
    assert browser.js("window.__gesturecast.connection.badMessages") == 0
    assert browser.call("page_errors") == []
