"""Stream helpers: synthetic stream descriptions and frames, a UDP collector, and the npm `osc` decoder."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
from pythonosc.osc_message_builder import OscMessageBuilder

from gesturecast.model.core.humanoid_bones import HUMAN_BODY_BONES
from gesturecast.stream.wire.frame import Frame, StreamInfo, allocate_frame
from gesturecast.stream.wire.osc_publisher import OscPublisher
from gesturecast.stream.wire.vmc_publisher import VmcPublisher
from helpers.prerequisites import missing

NODE_DIR = Path(__file__).resolve().parents[1] / "node"


def synthetic_info(joints: int = 30, humanoid: int = 24) -> StreamInfo:
    """A chain skeleton of `joints` joints driving the first `humanoid` HumanBodyBones."""
    names = tuple(f"Joint{index:03d}" for index in range(joints))
    offsets = np.tile([0.0, 0.1, 0.0], (joints, 1))
    return StreamInfo(
        names,
        tuple(range(-1, joints - 1)),
        offsets,
        30.0,
        styles=("calm", "lively"),
        humanoid_bones=HUMAN_BODY_BONES[:humanoid],
    )


def random_quaternions(rng: np.random.Generator, count: int) -> np.ndarray:
    """`count` random unit quaternions (w, x, y, z)."""
    values = rng.normal(size=(count, 4))
    return values / np.linalg.norm(values, axis=1, keepdims=True)


def synthetic_frames(info: StreamInfo, count: int, seed: int = 0) -> Iterator[Frame]:
    """Frames with random unit quaternions, reusing one Frame object as a real producer does."""
    rng = np.random.default_rng(seed)
    frame = allocate_frame(info)
    frame.humanoid_positions[:] = np.tile([0.0, 0.12, 0.01], (len(info.humanoid_bones), 1))
    for index in range(count):
        frame.index, frame.time = index, index / info.fps
        frame.root_position[:] = rng.normal(size=3)
        frame.root_rotation[:] = random_quaternions(rng, 1)[0]
        frame.local_rotations[:] = random_quaternions(rng, info.joint_count)
        frame.world_positions[:] = rng.normal(size=(info.joint_count, 3))
        frame.humanoid_rotations[:] = random_quaternions(rng, len(info.humanoid_bones))
        frame.audio_level = float(rng.uniform())
        frame.style = "calm"
        yield frame


def node_decoder_ready() -> None:
    """Skip (fail under CI) unless node and the npm `osc` package are available (installing it from the lock
    file if needed)."""
    if shutil.which("node") is None:
        missing("node is not installed: the independent npm `osc` decoder cannot run")
    if (NODE_DIR / "node_modules" / "osc").is_dir():
        return
    if shutil.which("npm") is None:
        missing("npm is not installed, so tests/node's `osc` package cannot be installed")
    done = subprocess.run(
        ["npm", "ci", "--no-audit", "--no-fund", "--omit=optional"],
        cwd=NODE_DIR,
        capture_output=True,
        text=True,
        timeout=300,
    )
    if done.returncode != 0:
        missing(f"`npm ci` in tests/node failed: {done.stderr.strip()[-300:]}")


def decode_with_node(send: Callable[[int], int]) -> list[dict]:
    """Run tests/node/decode.js, call `send(port) -> datagram count`, and return its JSON lines."""
    node_decoder_ready()
    process = subprocess.Popen(
        ["node", str(NODE_DIR / "decode.js"), "0"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        port = json.loads(process.stdout.readline())["port"]
        count = send(port)
        output, errors = process.communicate(f"{count}\n", timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 0, errors
    return [json.loads(line) for line in output.splitlines()]


def osc_message(address: str, *args: tuple[object, str]) -> bytes:
    """One OSC message built by python-osc; each argument is (value, type tag)."""
    builder = OscMessageBuilder(address)
    for value, tag in args:
        builder.add_arg(value, tag)
    return builder.build().dgram


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def send_datagrams(udp: socket.socket, port: int, datagrams: list[bytes]) -> None:
    """Send each datagram to 127.0.0.1:`port` from `udp`, then leave the receiver a moment (loopback delivery is
    immediate, its reading thread or poll may not be)."""
    for datagram in datagrams:
        udp.sendto(datagram, ("127.0.0.1", port))
    time.sleep(0.05)


class UdpCollector:
    """A UDP socket on 127.0.0.1 whose datagrams a thread collects (so the kernel buffer never overflows), each with
    its arrival time (time.monotonic()) in `arrivals`."""

    def __init__(self) -> None:
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind(("127.0.0.1", 0))
        self.socket.settimeout(0.2)
        self.port = self.socket.getsockname()[1]
        self.datagrams: list[bytes] = []
        self.arrivals: list[tuple[float, bytes]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._collect, daemon=True)
        self._thread.start()

    def _collect(self) -> None:
        while not self._stop.is_set():
            try:
                datagram = self.socket.recv(65536)
            except TimeoutError:
                continue
            self.arrivals.append((time.monotonic(), datagram))
            self.datagrams.append(datagram)

    def wait_for(self, count: int, timeout: float = 10.0) -> list[bytes]:
        """Wait until `count` datagrams arrived (or time out), stop, and return them."""
        deadline = time.monotonic() + timeout
        while len(self.datagrams) < count and time.monotonic() < deadline:
            time.sleep(0.01)
        self.stop()
        return self.datagrams

    def stop(self) -> None:
        """Stop collecting and close the socket (what arrived stays readable)."""
        self._stop.set()
        self._thread.join()
        self.socket.close()


def publish_paced(publisher: OscPublisher | VmcPublisher, frames: Iterator[Frame], pause: float = 0.001) -> None:
    """Publish frames with a short pause between them, so a slow decoder's socket buffer never overflows."""
    for frame in frames:
        publisher.publish(frame)
        time.sleep(pause)


def node_args(message: dict) -> tuple[str, list]:
    """(type tags, values) of an npm-osc message decoded with metadata: true."""
    return "".join(arg["type"] for arg in message["args"]), [arg["value"] for arg in message["args"]]
