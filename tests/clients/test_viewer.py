"""The browser viewer (clients/web) in the system's headless Chromium, against a live `gesturecast stream`:
frames counted and drawn, the skeleton moving on screen, the style controls reaching the server, and a
reconnect after the server is killed and restarted on the same port (the VRM preview: test_viewer_vrm.py)."""

from __future__ import annotations

import os
import shutil
import signal
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from helpers.browser import VIEWPORT, Browser, StreamProcess, frame_client, free_port, region, wait_until

REPO = Path(__file__).resolve().parents[2]
SCREENSHOT = REPO / "docs" / "screenshot-viewer.png"
SECOND_STYLE = "lively"


# ---------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def two_style_model(trained_run: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The 30-step model with a second named style (its first style's mean, shifted), so the selector has a choice."""
    import torch

    from gesturecast.model.nets.checkpoint import save_checkpoint

    content = torch.load(trained_run / "model.pt", map_location="cpu", weights_only=True)
    first = next(iter(content["styles"].values()))
    mu = torch.as_tensor(first["mu"], dtype=torch.float32)
    content["styles"][SECOND_STYLE] = {"mu": (mu + 1.5).tolist(), "logvar": list(first["logvar"])}
    path = tmp_path_factory.mktemp("viewer_model") / "two_styles.pt"
    save_checkpoint(path, {key: value for key, value in content.items() if key not in ("format", "version")})
    return path


@dataclass
class Live:
    """A running stream, the port it listens on, and the browser showing its viewer."""

    server: StreamProcess
    port: int
    browser: Browser
    model: Path
    wav: Path

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/"


@pytest.fixture(scope="module")
def live(two_style_model: Path, data_dir: Path, browser: Browser) -> Iterator[Live]:
    """`gesturecast stream` on a free port with the viewer open in Chromium, waiting for the first frames."""
    wav = data_dir / "speech" / "arctic_a0007.wav"
    port = free_port()
    state = Live(StreamProcess(two_style_model, wav, port), port, browser, two_style_model, wav)
    try:
        browser.open(state.url)
        browser.wait_for("window.__gesturecast && window.__gesturecast.state.frame !== null", timeout=20)
        yield state
    finally:
        state.server.stop()


def frame_counter(browser: Browser) -> int:
    """The frame index shown in the page's panel (-1 before the first frame)."""
    text = browser.js("document.getElementById('frame-index').textContent")
    return int(text) if text.strip().isdigit() else -1


# ---------------------------------------------------------------- tests


def test_viewer_counts_frames_and_draws_a_moving_skeleton(live: Live, tmp_path: Path) -> None:
    browser = live.browser
    first = wait_until(lambda: max(frame_counter(browser), 0), 10, "a frame index in the panel")
    assert browser.js("document.getElementById('status').dataset.state") == "connected"
    names = browser.js("window.__gesturecast.state.hello.jointNames")
    assert names == server_hello(live.port)["joint_names"]

    shots, boxes = [tmp_path / "a.png", tmp_path / "b.png"], []
    for shot in shots:
        boxes.append(browser.js("window.__gesturecast.view.bounds"))
        browser.call("screenshot", path=str(shot))
        time.sleep(1.0)
    assert frame_counter(browser) >= first + 20, "the frame counter should advance by about 30 a second"
    box = region(*boxes)
    assert box["width"] > 60 and box["height"] > 150, f"skeleton drawn too small or off screen: {boxes}"
    assert box["x"] > 0 and box["y"] >= 0 and box["x"] + box["width"] < VIEWPORT[0] - 250, boxes
    diff = browser.call("pixel_diff", a=str(shots[0]), b=str(shots[1]), clip=box)
    assert diff["changed"] > 30, f"the skeleton did not move on screen in 1 s: {diff}"
    outside = browser.call(
        "pixel_diff",
        a=str(shots[0]),
        b=str(shots[1]),
        clip={"x": 0, "y": 0, "width": max(1, box["x"] - 1), "height": 200},
    )
    assert outside["changed"] < diff["changed"], "changes belong in the skeleton's region"

    fetched = browser.js("performance.getEntriesByType('resource').map(entry => entry.name)")
    assert not any("vendor/" in name for name in fetched), "three.js is loaded only for a VRM"
    fps = float(browser.js("document.getElementById('fps').textContent"))
    assert 15 < fps < 45, fps
    assert "ms" in browser.js("document.getElementById('latency').textContent")
    assert browser.call("page_errors") == []
    if not SCREENSHOT.exists() or os.environ.get("GESTURECAST_UPDATE_SCREENSHOT") == "1":
        SCREENSHOT.parent.mkdir(exist_ok=True)
        shutil.copyfile(shots[1], SCREENSHOT)


def server_hello(port: int) -> dict[str, Any]:
    """The hello a plain client receives from the same server."""
    with frame_client(port) as client:
        return client.hello


def test_style_controls_reach_the_server(live: Live) -> None:
    browser = live.browser
    with frame_client(live.port) as client:
        styles = browser.js("[...document.getElementById('style-select').options].map(o => o.value)")
        assert styles == client.hello["styles"] and SECOND_STYLE in styles
        browser.call("select", selector="#style-select", value=SECOND_STYLE)
        assert client.next_style(SECOND_STYLE), "the server's frames never switched to the chosen style"
        browser.wait_for(f"document.getElementById('active-style').textContent === {SECOND_STYLE!r}")

        browser.call("click", selector="#pause")
        wait_until(lambda: _still(client.positions(4)), 10, "paused frames (the same pose again and again)")
        browser.call("click", selector="#pause")
        wait_until(lambda: not _still(client.positions(4)), 10, "moving frames after resume")

        browser.call("select", selector="#blend-select", value=styles[0])
        browser.js(
            "(() => { const s = document.getElementById('blend-weight'); s.value = '0.4';"
            " s.dispatchEvent(new Event('change')); })()"
        )
        browser.call("click", selector="#variation")
        time.sleep(0.5)
    assert "ignored control" not in live.server.output, live.server.output  # rejected by the server's parser


def _still(frames: list[np.ndarray]) -> bool:
    """True when every frame has the same world positions as the first."""
    return len(frames) > 1 and all(np.array_equal(frames[0], other) for other in frames[1:])


def test_viewer_reconnects_after_the_server_restarts(live: Live) -> None:
    browser = live.browser
    assert browser.js("window.__gesturecast.connection.connections") == 1
    output = live.server.stop(signal.SIGTERM)
    assert "streamed" in output and "ignored control" not in output, output
    browser.wait_for("document.getElementById('status').dataset.state === 'reconnecting'", timeout=10)
    old_index = frame_counter(browser)
    live.server = StreamProcess(live.model, live.wav, live.port)
    browser.wait_for(
        "window.__gesturecast.connection.connections === 2 && window.__gesturecast.state.connected"
        " && window.__gesturecast.stats.frames > 10",
        timeout=20,
    )
    assert browser.js("document.getElementById('status').dataset.state") == "connected"
    assert frame_counter(browser) < old_index, "the counter shows the restarted stream's frames"
