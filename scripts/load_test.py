"""Load test of the WebSocket server on loopback: many reading clients (in other processes, as real
receivers are) plus clients that never read, frames published at a fixed rate; prints what each reading
client received and how late, what the stuck clients cost, and the server process's CPU.

    python scripts/load_test.py                      # 200 readers + 20 stuck clients, 60 s at 30 fps
    python scripts/load_test.py --clients 50 --stuck 5 --seconds 8
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing
import resource
import socket
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from websockets.asyncio.client import ClientConnection, connect

from gesturecast.model.core.humanoid_bones import HUMAN_BODY_BONES
from gesturecast.stream.wire.frame import Frame, StreamInfo, allocate_frame
from gesturecast.stream.wire.ws_protocol import decode_frame, encode_frame
from gesturecast.stream.wire.ws_server import WebSocketServer

REQUIRED_FRACTION = 0.99
SILENCE_S = 2.0  # a reader stops after this long without a frame
DELAY_SAMPLE = 20_000  # delays each reader process sends back (a random subset)


@dataclass
class LoadReport:
    """Figures of one load test run."""

    clients: int
    stuck: int
    seconds: float
    fps: float
    frame_bytes: int
    published: int
    coalesced: int
    received: list[int] = field(default_factory=list)  # frames each reading client got
    delays_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))  # publish -> client, sampled
    stuck_skipped: list[int] = field(default_factory=list)
    stuck_max_buffered: int = 0
    stuck_still_connected: int = 0
    server_cpu_fraction: float = 0.0  # CPU of the server process (server thread + publisher) per wall second

    @property
    def worst_fraction(self) -> float:
        """The smallest share of published frames any reading client received."""
        return min(self.received) / self.published if self.received and self.published else 0.0

    def passed(self) -> bool:
        """Every reading client connected and received at least REQUIRED_FRACTION of the frames."""
        return len(self.received) == self.clients and self.worst_fraction >= REQUIRED_FRACTION

    def text(self) -> str:
        """The printed report."""
        got = np.asarray(self.received)
        p50, p99, worst = np.percentile(self.delays_ms, [50, 99, 100]) if self.delays_ms.size else [np.nan] * 3
        lines = [
            f"{self.clients} reading + {self.stuck} never-reading WebSocket clients, {self.seconds:g} s at "
            f"{self.fps:g} fps, {self.frame_bytes}-byte frames",
            f"published {self.published} frames ({self.coalesced} coalesced by the server)",
            f"reading clients: {len(got)} connected; frames received min {got.min() if got.size else 0} "
            f"({100 * self.worst_fraction:.2f}%), median {np.median(got) if got.size else 0:.0f}, "
            f"max {got.max() if got.size else 0}",
            f"delay publish -> client: p50 {p50:.2f} ms, p99 {p99:.2f} ms, max {worst:.1f} ms",
            f"never-reading clients: skipped {min(self.stuck_skipped, default=0)}..{max(self.stuck_skipped, default=0)}"
            f" frames each, write buffer max {self.stuck_max_buffered} B, still connected at the end "
            f"{self.stuck_still_connected}",
            f"server process CPU: {100 * self.server_cpu_fraction:.0f}% of one core",
            f"result: {'PASS' if self.passed() else 'FAIL'} (each reading client >= {100 * REQUIRED_FRACTION:g}%)",
        ]
        return "\n".join(lines)


def stream_info(joints: int = 24, bones: int = 24) -> StreamInfo:
    """A chain skeleton the size of the shipped model's (24 joints) driving `bones` humanoid bones."""
    names = tuple(f"Joint{index:02d}" for index in range(joints))
    return StreamInfo(
        names,
        tuple(range(-1, joints - 1)),
        np.tile([0.0, 0.1, 0.0], (joints, 1)),
        30.0,
        humanoid_bones=HUMAN_BODY_BONES[:bones],
    )


def random_frame(info: StreamInfo, rng: np.random.Generator) -> Frame:
    """A frame of random unit quaternions and positions."""
    frame = allocate_frame(info)
    for array in (frame.root_rotation, frame.local_rotations, frame.humanoid_rotations):
        values = rng.normal(size=array.shape)
        array[:] = values / np.linalg.norm(values, axis=-1, keepdims=True)
    frame.world_positions[:] = rng.normal(size=frame.world_positions.shape)
    return frame


def publish(server: WebSocketServer, frame: Frame, seconds: float, fps: float) -> int:
    """Publish `frame` at `fps` to absolute deadlines for `seconds`, stamping each with perf_counter()."""
    start, count = time.perf_counter(), int(round(seconds * fps))
    for index in range(count):
        time.sleep(max(0.0, start + index / fps - time.perf_counter()))
        frame.index, frame.time = index, time.perf_counter()
        server.publish(frame)
    return count


def reader_process(url: str, clients: int, queue: multiprocessing.Queue) -> None:
    """`clients` reading connections in one process; reports "ready", then (frame counts, sampled delays)."""

    async def read(connection: ClientConnection, delays: list[float]) -> int:
        count = 0
        try:
            while True:
                message = await asyncio.wait_for(connection.recv(), SILENCE_S)
                if isinstance(message, bytes):
                    delays.append(time.perf_counter() - decode_frame(message).time)
                    count += 1
        except (TimeoutError, OSError):
            pass
        await connection.close()
        return count

    async def main() -> None:
        connections = [await connect(url, compression=None, proxy=None, open_timeout=30) for _ in range(clients)]
        for connection in connections:
            json.loads(await connection.recv())  # the hello
        queue.put("ready")
        delays: list[float] = []
        counts = await asyncio.gather(*(read(connection, delays) for connection in connections))
        sample = np.asarray(delays) * 1e3
        if sample.size > DELAY_SAMPLE:
            sample = np.random.default_rng(0).choice(sample, DELAY_SAMPLE, replace=False)
        queue.put((list(counts), sample))

    asyncio.run(main())


def stuck_client(port: int) -> socket.socket:
    """A client that completes the WebSocket handshake with a tiny receive buffer and then never reads."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect(("127.0.0.1", port))
    sock.sendall(
        f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n".encode()
    )
    head = b""
    while b"\r\n\r\n" not in head:
        chunk = sock.recv(1)
        if not chunk:
            raise ConnectionError("the server closed a stuck client's handshake")
        head += chunk
    if not head.startswith(b"HTTP/1.1 101"):
        raise ConnectionError(f"handshake refused: {head[:40]!r}")
    return sock


def _cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def run_load(
    clients: int = 200, stuck: int = 20, seconds: float = 60.0, fps: float = 30.0, processes: int = 2, seed: int = 0
) -> LoadReport:
    """Run one load test and return its figures (readers in `processes` spawned processes)."""
    info = stream_info()
    frame = random_frame(info, np.random.default_rng(seed))
    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    shares = [clients // processes + (1 if k < clients % processes else 0) for k in range(processes)]
    with WebSocketServer("127.0.0.1", 0, info=info) as server:
        url = f"ws://127.0.0.1:{server.port}/"
        readers = [context.Process(target=reader_process, args=(url, n, queue), daemon=True) for n in shares if n]
        for reader in readers:
            reader.start()
        for _ in readers:
            if queue.get(timeout=120) != "ready":
                raise RuntimeError("a reader process failed to connect")
        sockets = [stuck_client(server.port) for _ in range(stuck)]
        stuck_ports = {sock.getsockname()[1] for sock in sockets}
        wall, cpu = time.perf_counter(), _cpu_seconds()
        published = publish(server, frame, seconds, fps)
        cpu_fraction = (_cpu_seconds() - cpu) / (time.perf_counter() - wall)
        stats = server.stats
        results = [queue.get(timeout=SILENCE_S + 60) for _ in readers]
        for reader in readers:
            reader.join(timeout=10)
        for sock in sockets:
            sock.close()
    stuck_stats = [c for c in stats.per_client if int(c.address.rsplit(":", 1)[1]) in stuck_ports]
    return LoadReport(
        clients=clients,
        stuck=stuck,
        seconds=seconds,
        fps=fps,
        frame_bytes=len(encode_frame(frame)),
        published=published,
        coalesced=stats.frames_coalesced,
        received=[count for counts, _ in results for count in counts],
        delays_ms=np.concatenate([sample for _, sample in results]) if results else np.zeros(0),
        stuck_skipped=[c.frames_skipped for c in stuck_stats],
        stuck_max_buffered=max((c.max_buffered for c in stuck_stats), default=0),
        stuck_still_connected=len(stuck_stats),
        server_cpu_fraction=cpu_fraction,
    )


def main(argv: list[str] | None = None) -> int:
    """Command line: run the load test, print the report; exit 1 when a reading client got < 99%."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=200, help="reading clients")
    parser.add_argument("--stuck", type=int, default=20, help="clients that never read")
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--processes", type=int, default=2, help="processes the reading clients run in")
    args = parser.parse_args(argv)
    report = run_load(args.clients, args.stuck, args.seconds, args.fps, args.processes)
    print(report.text())
    return 0 if report.passed() else 1


if __name__ == "__main__":
    sys.exit(main())
