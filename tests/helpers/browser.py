"""Driving the browser viewer from tests: the system Chromium through tests/browser/driver.js, a `gesturecast
stream` child process, a plain WebSocket client of the same server, and small polling and screen-box helpers."""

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
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from helpers.prerequisites import missing

BROWSER_DIR = Path(__file__).resolve().parents[1] / "browser"
VIEWPORT = (1280, 720)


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
    done = subprocess.run(
        ["npm", "ci", "--no-audit", "--no-fund"], cwd=BROWSER_DIR, capture_output=True, text=True, timeout=300
    )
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
        self.process = subprocess.Popen(
            ["node", str(BROWSER_DIR / "driver.js")],
            cwd=BROWSER_DIR,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._log,
            text=True,
        )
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
        command = [
            sys.executable,
            "-m",
            "gesturecast.stream.cli",
            "stream",
            "--model",
            str(model),
            "--wav",
            str(wav),
            "--loop",
            "--ws",
            f"127.0.0.1:{port}",
        ]
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}
        self.process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()
        wait_until(
            lambda: any("WebSocket ->" in line for line in self.lines) or self.process.poll() is not None,
            60,
            "the stream to start listening",
        )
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
