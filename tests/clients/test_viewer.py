"""The browser viewer (clients/web) in the system's headless Chromium, against a live `gesturecast stream`:
frames counted and drawn, the skeleton moving on screen, the style controls reaching the server, and a
reconnect after the server is killed and restarted on the same port."""

from __future__ import annotations

import json
import os
import queue
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from helpers.prerequisites import missing

REPO = Path(__file__).resolve().parents[2]
BROWSER_DIR = REPO / "tests" / "browser"
SCREENSHOT = REPO / "docs" / "screenshot-viewer.png"
VIEWPORT = (1280, 720)
SECOND_STYLE = "lively"


# ---------------------------------------------------------------- helpers


def chromium_path() -> str:
    """The system Chromium, or skip (fail under CI, which installs the Debian package `chromium`)."""
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found is None:
        missing("chromium is not installed (apt-get install chromium): the viewer cannot be tested")
    return found


def driver_ready() -> None:
    """Skip (fail under CI) unless node is present; install tests/browser's playwright-core from its lock file
    if needed."""
    if shutil.which("node") is None:
        missing("node is not installed: tests/browser/driver.js cannot run")
    if (BROWSER_DIR / "node_modules" / "playwright-core").is_dir():
        return
    if shutil.which("npm") is None:
        missing("npm is not installed, so tests/browser's playwright-core cannot be installed")
    done = subprocess.run(["npm", "ci", "--no-audit", "--no-fund"], cwd=BROWSER_DIR, capture_output=True,
                          text=True, timeout=300)
    if done.returncode != 0:
        missing(f"`npm ci` in tests/browser failed: {done.stderr.strip()[-300:]}")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def wait_until(condition: Callable[[], Any], timeout: float, what: str, interval: float = 0.05) -> Any:
    """Poll `condition` until it returns something truthy; fail naming `what` after `timeout` seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(interval)
    pytest.fail(f"timed out after {timeout:.0f} s waiting for {what}")


class Browser:
    """tests/browser/driver.js: one headless Chromium page, commanded with one JSON line per call."""

    def __init__(self, executable: str, log_path: Path) -> None:
        self.executable = executable
        self._log = log_path.open("w")
        self.process = subprocess.Popen(["node", str(BROWSER_DIR / "driver.js")], cwd=BROWSER_DIR,
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log, text=True)
        self._replies: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.process.stdout:
            self._replies.put(line)

    def call(self, command: str, timeout: float = 30.0, **args: Any) -> Any:
        """Run one driver command and return its value; a driver error fails the test with its message."""
        self.process.stdin.write(json.dumps({"command": command, **args}) + "\n")
        self.process.stdin.flush()
        try:
            reply = json.loads(self._replies.get(timeout=timeout))
        except queue.Empty:
            pytest.fail(f"browser driver gave no answer to {command} within {timeout:.0f} s")
        if not reply["ok"]:
            pytest.fail(f"browser driver: {command} failed: {reply['error']}")
        return reply["value"]

    def open(self, url: str) -> None:
        """Launch Chromium (fresh profile) on `url`."""
        self.call("open", url=url, width=VIEWPORT[0], height=VIEWPORT[1], executable=self.executable)

    def js(self, expression: str) -> Any:
        """The value of a JavaScript expression in the page."""
        return self.call("eval", expression=expression)

    def wait_for(self, expression: str, timeout: float = 15.0) -> Any:
        """Wait in the page until `expression` is truthy; returns its value."""
        return self.call("wait_for", timeout=timeout + 5, expression=expression, timeout_ms=int(timeout * 1000))

    def close(self) -> None:
        if self.process.poll() is None:
            try:
                self.call("close", timeout=15)
            finally:
                self.process.stdin.close()
                try:
                    self.process.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    self.process.kill()
                    self.process.wait()
        self._log.close()


class StreamProcess:
    """`gesturecast stream --wav ... --loop --ws 127.0.0.1:PORT` as a child process, its output collected."""

    def __init__(self, model: Path, wav: Path, port: int) -> None:
        command = [sys.executable, "-m", "gesturecast.stream.cli", "stream", "--model", str(model), "--wav", str(wav),
                   "--loop", "--ws", f"127.0.0.1:{port}"]
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}
        self.process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()
        wait_until(lambda: any("WebSocket ->" in line for line in self.lines) or self.process.poll() is not None,
                   60, "the stream to start listening")
        assert self.process.poll() is None, "".join(self.lines)

    def _read(self) -> None:
        for line in self.process.stdout:
            self.lines.append(line)

    @property
    def output(self) -> str:
        return "".join(self.lines)

    def stop(self, sig: int = signal.SIGTERM) -> str:
        """Send `sig`, wait for the exit, and return everything the process printed."""
        if self.process.poll() is None:
            self.process.send_signal(sig)
            try:
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return self.output


class FrameClient:
    """A plain Python WebSocket client of the same server: the server's side of what the page asks for."""

    def __init__(self, connection: Any) -> None:
        self.connection = connection
        self.hello = json.loads(connection.recv(timeout=10))

    def next_style(self, name: str, timeout: float = 10.0) -> bool:
        """Read messages until the server announces that its frames carry style `name`."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                message = self.connection.recv(timeout=max(0.01, deadline - time.monotonic()))
            except TimeoutError:
                return False
            if isinstance(message, str) and json.loads(message) == {"type": "style", "name": name}:
                return True
        return False

    def positions(self, count: int, timeout: float = 10.0) -> list[np.ndarray]:
        """World positions of the next `count` frames."""
        from gesturecast.stream.wire.ws_protocol import decode_frame

        result: list[np.ndarray] = []
        deadline = time.monotonic() + timeout
        while len(result) < count and time.monotonic() < deadline:
            message = self.connection.recv(timeout=max(0.01, deadline - time.monotonic()))
            if isinstance(message, bytes):
                result.append(decode_frame(message).world_positions.copy())
        return result



@contextmanager
def frame_client(port: int) -> Iterator[FrameClient]:
    """A FrameClient connected to ws://127.0.0.1:PORT/ for the duration of a `with` block."""
    from websockets.sync.client import connect

    with connect(f"ws://127.0.0.1:{port}/", compression=None, max_queue=None, close_timeout=2) as connection:
        yield FrameClient(connection)


def region(*boxes: dict[str, float], pad: int = 6) -> dict[str, int]:
    """The pixel box covering every screen box {left, top, right, bottom}, padded, inside the viewport."""
    left = max(0, int(min(box["left"] for box in boxes)) - pad)
    top = max(0, int(min(box["top"] for box in boxes)) - pad)
    right = min(VIEWPORT[0], int(max(box["right"] for box in boxes)) + pad)
    bottom = min(VIEWPORT[1], int(max(box["bottom"] for box in boxes)) + pad)
    return {"x": left, "y": top, "width": right - left, "height": bottom - top}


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


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Browser]:
    """The driver process with Chromium (launched by the first `open`)."""
    executable = chromium_path()
    driver_ready()
    driver = Browser(executable, tmp_path_factory.mktemp("browser") / "driver.log")
    yield driver
    driver.close()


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
    outside = browser.call("pixel_diff", a=str(shots[0]), b=str(shots[1]),
                           clip={"x": 0, "y": 0, "width": max(1, box["x"] - 1), "height": 200})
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
        browser.js("(() => { const s = document.getElementById('blend-weight'); s.value = '0.4';"
                   " s.dispatchEvent(new Event('change')); })()")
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
    browser.wait_for("window.__gesturecast.connection.connections === 2 && window.__gesturecast.state.connected"
                     " && window.__gesturecast.stats.frames > 10", timeout=20)
    assert browser.js("document.getElementById('status').dataset.state") == "connected"
    assert frame_counter(browser) < old_index, "the counter shows the restarted stream's frames"


# ---------------------------------------------------------------- the VRM preview, on a known pose

# A small humanoid in the T-pose of VRM 1.0 (character faces +Z, its left on +X), metres: bone, parent, offset.
AVATAR: tuple[tuple[str, str | None, tuple[float, float, float]], ...] = (
    ("Hips", None, (0.0, 0.95, 0.0)), ("Spine", "Hips", (0.0, 0.1, 0.0)), ("Chest", "Spine", (0.0, 0.12, 0.0)),
    ("UpperChest", "Chest", (0.0, 0.12, 0.0)), ("Neck", "UpperChest", (0.0, 0.12, 0.0)),
    ("Head", "Neck", (0.0, 0.1, 0.0)),
    *((f"{side}{name}", f"{side}{parent}" if parent != "UpperChest" else parent, (sign * x, y, z))
      for side, sign in (("Left", 1.0), ("Right", -1.0))
      for name, parent, (x, y, z) in (
          ("Shoulder", "UpperChest", (0.04, 0.08, 0.0)), ("UpperArm", "Shoulder", (0.1, 0.0, 0.0)),
          ("LowerArm", "UpperArm", (0.26, 0.0, 0.0)), ("Hand", "LowerArm", (0.24, 0.0, 0.0)),
          ("ThumbProximal", "Hand", (0.02, 0.0, 0.02)), ("ThumbIntermediate", "ThumbProximal", (0.03, 0.0, 0.01)),
          ("ThumbDistal", "ThumbIntermediate", (0.025, 0.0, 0.0)))),
    *((f"{side}{name}", f"{side}{parent}" if parent != "Hips" else parent, (sign * x, y, z))
      for side, sign in (("Left", 1.0), ("Right", -1.0))
      for name, parent, (x, y, z) in (
          ("UpperLeg", "Hips", (0.09, -0.05, 0.0)), ("LowerLeg", "UpperLeg", (0.0, -0.42, 0.0)),
          ("Foot", "LowerLeg", (0.0, -0.42, 0.0)), ("Toes", "Foot", (0.0, -0.05, 0.12)))),
)
# The known pose: local rotations (axis, degrees) of some bones, the rest at identity, and the root.
POSE = {"Spine": ((1, 0, 0), 12.0), "LeftShoulder": ((0, 0, 1), 15.0), "LeftUpperArm": ((0.3, 0.2, -0.9), 60.0),
        "LeftLowerArm": ((0, 1, 0.2), 70.0), "LeftThumbIntermediate": ((0, 0.4, 1), 40.0),
        "RightUpperArm": ((0.1, -0.5, 1), 50.0), "Head": ((0.2, 1, 0), -25.0), "LeftUpperLeg": ((1, 0, 0), -30.0)}
ROOT_YAW_DEGREES = 30.0
ROOT_POSITION = (0.4, 0.0, -0.3)
CHECKED_BONES = ("LeftUpperArm", "LeftLowerArm", "LeftThumbIntermediate", "RightUpperArm", "Head", "LeftUpperLeg",
                 "Spine")


def axis_angle(axis: tuple[float, ...], degrees: float) -> np.ndarray:
    """A unit quaternion (w, x, y, z)."""
    from gesturecast.model.geometry.rotations import quat_from_axis_angle

    direction = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.asarray(quat_from_axis_angle(direction, np.radians(degrees)), dtype=float)


def vrm_name(unity: str, version: str) -> str:
    """The bone's name in a VRM file: lowerCamelCase; VRM 1.0 shifts the thumb names (Proximal -> Metacarpal...)."""
    if version == "1.0" and "Thumb" in unity:
        for old, new in (("Proximal", "Metacarpal"), ("Intermediate", "Proximal")):
            if unity.endswith(old):
                unity = unity[: -len(old)] + new
                break
    return unity[0].lower() + unity[1:]


def build_vrm(version: str) -> bytes:
    """A skeleton-only glTF 2.0 binary (.vrm) of AVATAR with the VRMC_vrm 1.0 or the VRM 0.x extension.
    VRM 0.x models face -Z, so their offsets are AVATAR's turned 180 degrees about Y. Nodes carry the Unity names."""
    index = {bone: i for i, (bone, _, _) in enumerate(AVATAR)}
    turn = np.array([1.0, 1.0, 1.0]) if version == "1.0" else np.array([-1.0, 1.0, -1.0])
    nodes = [{"name": bone, "translation": (np.asarray(offset) * turn).tolist(),
              "children": [index[child] for child, parent, _ in AVATAR if parent == bone]} for bone, _, offset in AVATAR]
    for node in nodes:
        if not node["children"]:
            del node["children"]
    if version == "1.0":
        extension = {"VRMC_vrm": {
            "specVersion": "1.0",
            "meta": {"name": "gesturecast test avatar", "version": "1", "authors": ["gesturecast tests"],
                     "licenseUrl": "https://vrm.dev/licenses/1.0/"},
            "humanoid": {"humanBones": {vrm_name(bone, version): {"node": i} for i, (bone, _, _) in enumerate(AVATAR)}},
        }}
    else:
        extension = {"VRM": {
            "specVersion": "0.0",
            "meta": {"title": "gesturecast test avatar", "version": "1", "author": "gesturecast tests"},
            "humanoid": {"humanBones": [{"bone": vrm_name(bone, version), "node": i, "useDefaultValues": True}
                                        for i, (bone, _, _) in enumerate(AVATAR)]},
        }}
    document = {"asset": {"version": "2.0", "generator": "gesturecast tests"}, "scene": 0,
                "scenes": [{"nodes": [index["Hips"]]}], "nodes": nodes,
                "extensionsUsed": list(extension), "extensions": extension}
    payload = json.dumps(document).encode()
    payload += b" " * (-len(payload) % 4)
    chunk = len(payload).to_bytes(4, "little") + b"JSON" + payload
    return b"glTF" + (2).to_bytes(4, "little") + (12 + len(chunk)).to_bytes(4, "little") + chunk


def expected_world(bone_rotations: dict[str, np.ndarray], root: np.ndarray) -> dict[str, np.ndarray]:
    """World positions of AVATAR's bones in the known pose (humanoid FK, root rotation and position applied)."""
    from gesturecast.model.geometry.rotations import quat_apply, quat_mul

    rotation: dict[str | None, np.ndarray] = {None: root}
    position: dict[str | None, np.ndarray] = {None: np.asarray(ROOT_POSITION, dtype=float)}
    for bone, parent, offset in AVATAR:
        position[bone] = position[parent] + quat_apply(rotation[parent], np.asarray(offset, dtype=float))
        rotation[bone] = quat_mul(rotation[parent], bone_rotations[bone])
    return {bone: value for bone, value in position.items() if bone is not None}


class Publishing:
    """Publish one frame at 30 fps from a thread while a `with` block runs."""

    def __init__(self, server: Any, frame: Any) -> None:
        self.server, self.frame = server, frame
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.frame.index += 1
            self.frame.time = self.frame.index / 30.0
            self.server.publish(self.frame)
            self._stop.wait(1 / 30)

    def __enter__(self) -> Publishing:
        self._thread.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self._stop.set()
        self._thread.join()


def test_vendored_three_vrm_bundle_is_packaged_and_small() -> None:
    from gesturecast.stream.live.session import packaged_viewer

    bundle = packaged_viewer() / "vendor" / "three-vrm.js"
    assert bundle.is_file() and bundle.stat().st_size < 2 * 1024 * 1024, bundle
    head = bundle.read_text(encoding="utf-8")[:300]
    assert "clients/web-build" in head  # names the command that regenerates it


def known_pose_stream() -> tuple[Any, Any, dict[str, np.ndarray]]:
    """The StreamInfo of AVATAR as the source skeleton, a frame in the known pose, and the bone rotations."""
    from gesturecast.stream.wire.frame import StreamInfo, allocate_frame

    names = tuple(bone for bone, _, _ in AVATAR)
    parents = tuple(names.index(parent) if parent else -1 for _, parent, _ in AVATAR)
    info = StreamInfo(names, parents, np.array([offset for _, _, offset in AVATAR]), 30.0, styles=("test",),
                      humanoid_bones=names)
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    rotations = {bone: axis_angle(*POSE[bone]) if bone in POSE else identity for bone in names}
    root = axis_angle((0, 1, 0), ROOT_YAW_DEGREES)
    frame = allocate_frame(info)
    frame.root_position[:] = ROOT_POSITION
    frame.root_rotation[:] = root
    frame.humanoid_rotations[:] = np.stack([rotations[bone] for bone in names])
    frame.local_rotations[:] = frame.humanoid_rotations
    world = expected_world(rotations, root)
    frame.world_positions[:] = np.stack([world[bone] for bone in names])
    frame.style = "test"
    return info, frame, rotations


def same_rotation(xyzw: list[float], wxyz: np.ndarray) -> bool:
    """True when two unit quaternions (x, y, z, w) and (w, x, y, z) are the same rotation (float32 accuracy)."""
    other = np.array([wxyz[1], wxyz[2], wxyz[3], wxyz[0]])
    return abs(abs(float(np.dot(np.asarray(xyzw), other))) - 1.0) < 1e-5


def test_vrm_preview_follows_the_humanoid_rotations(browser: Browser, tmp_path: Path) -> None:
    from gesturecast.stream.live.session import packaged_viewer
    from gesturecast.stream.wire.ws_server import WebSocketServer

    info, frame, rotations = known_pose_stream()
    expected = expected_world(rotations, frame.root_rotation)
    children = {parent: bone for bone, parent, _ in AVATAR}  # one child per bone is enough for directions
    with WebSocketServer("127.0.0.1", 0, info=info, static_dir=packaged_viewer()) as server, Publishing(server, frame):
        browser.open(f"http://127.0.0.1:{server.port}/")
        browser.wait_for("window.__gesturecast && window.__gesturecast.state.frame !== null", timeout=20)
        for version, label in (("1.0", "VRM 1.0"), ("0.0", "VRM 0.x")):
            path = tmp_path / f"avatar-{version}.vrm"
            path.write_bytes(build_vrm(version))
            browser.call("set_files", selector="#vrm-file", path=str(path))
            status = browser.wait_for(f"(t => t.startsWith({path.name + ':'!r}) && t)"
                                      "(document.getElementById('vrm-status').textContent)", timeout=30)
            assert label in status and f"{len(AVATAR)} bones driven" in status, status
            browser.wait_for("window.__gesturecast.overlays.length === 1 && "
                             "window.__gesturecast.overlays[0].framesApplied > 3", timeout=10)
            for bone in CHECKED_BONES:
                page = browser.js(f"window.__gesturecast.overlays[0].normalizedQuaternion({vrm_name(bone, '1.0')!r})")
                streamed = rotations[bone] * (np.array([1.0, -1.0, 1.0, -1.0]) if version == "0.0" else 1.0)
                assert same_rotation(page, streamed), (version, bone, page, rotations[bone])
            for bone in (*(b for b in CHECKED_BONES if b in children), "Hips"):
                child = children[bone]
                start, end = (np.array(browser.js(f"window.__gesturecast.overlays[0].nodeWorldPosition({name!r})"))
                              for name in (bone, child))
                np.testing.assert_allclose(end - start, expected[child] - expected[bone], atol=2e-5,
                                           err_msg=f"{version}: {bone}->{child} points the wrong way")
                np.testing.assert_allclose(start, expected[bone], atol=2e-5, err_msg=f"{version}: {bone} misplaced")
            drawn = browser.js("(() => { const g = window.__gesturecast, stage = document.getElementById('stage');"
                               " const p = g.overlays[0].nodeWorldPosition('LeftHand');"
                               " return [g.overlays[0].screenPosition('LeftHand'),"
                               " g.camera.view(stage.clientWidth, stage.clientHeight).project(p).slice(0, 2)]; })()")
            np.testing.assert_allclose(drawn[0], drawn[1], atol=0.5, err_msg="avatar and skeleton views disagree")
        assert browser.call("page_errors") == []
