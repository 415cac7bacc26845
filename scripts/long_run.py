"""Endurance run of the whole live path: looped audio as fast as possible with every publisher on (raw OSC
and VMC into local receivers, WebSocket with a connected client that sends controls, optionally a BVH
recording), every frame checked. Prints NaN frames, RSS growth, frames dropped, the root's distance from
the origin in anchored mode, and what the receivers got.

    python scripts/long_run.py --model MODEL.pt --wav SPEECH.wav                  # one hour of audio
    python scripts/long_run.py --model MODEL.pt --wav SPEECH.wav --seconds 120 --record /tmp/long.bvh
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing
import os
import socket
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from websockets.asyncio.client import connect

from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.stream.live.session import SessionOptions, build_engine
from gesturecast.stream.live.streaming_generator import ANCHOR_RADIUS_M
from gesturecast.stream.wire.frame import Frame
from gesturecast.stream.wire.ws_server import WebSocketServer

MAX_RSS_GROWTH_MB = 20.0
RSS_EVERY_S = 10.0  # audio seconds between RSS samples
CONTROL_EVERY_S = 1.0  # wall seconds between the WebSocket client's control messages
OSC_FRAME_PREFIX = b"/gesturecast/frame\0"
OSC_INDEX_OFFSET = 28  # address (20 bytes) + type tags ",ififs" (8 bytes), then the int32 frame index


def rss_mb() -> float:
    """Resident set size of this process now, MB (Linux /proc; peak RSS elsewhere)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


class FrameChecks:
    """A publisher that checks every frame: consecutive indices, finite values, the root's distance from the
    origin; and samples RSS every RSS_EVERY_S of audio."""

    def __init__(self) -> None:
        self.frames = 0
        self.gaps = 0
        self.nan_frames = 0
        self.root_max_m = 0.0
        self.rss: list[tuple[float, float]] = []  # (audio seconds, MB)
        self._next_rss = 0.0

    def publish(self, frame: Frame) -> None:
        if frame.index != self.frames:
            self.gaps += 1
        self.frames += 1
        values = (
            frame.root_position,
            frame.root_rotation,
            frame.local_rotations,
            frame.world_positions,
            frame.humanoid_rotations,
        )
        if not all(np.isfinite(v).all() for v in values):
            self.nan_frames += 1
        self.root_max_m = max(self.root_max_m, float(np.linalg.norm(frame.root_position)))
        if frame.time >= self._next_rss:
            self.rss.append((frame.time, rss_mb()))
            self._next_rss += RSS_EVERY_S

    def close(self) -> None:
        self.rss.append((self.rss[-1][0] if self.rss else 0.0, rss_mb()))


class _Counter(asyncio.DatagramProtocol):
    """Counts the datagrams of one UDP receiver and the OSC frame headers among them."""

    def __init__(self) -> None:
        self.datagrams = 0
        self.frames = 0

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        self.datagrams += 1
        self.frames += data.startswith(OSC_FRAME_PREFIX)


def receiver_process(commands: multiprocessing.Queue, results: multiprocessing.Queue) -> None:
    """The receivers, in their own process as real ones are: UDP sinks for OSC and VMC, and a WebSocket client
    that reads everything and sends a control every CONTROL_EVERY_S (variations, and now and then a style the
    model does not have, which must be ignored). Protocol: results <- ports; commands -> WebSocket port;
    results <- "ready"; commands -> "stop"; results <- counts."""
    asyncio.run(_receive(commands, results))


async def _receive(commands: multiprocessing.Queue, results: multiprocessing.Queue) -> None:
    loop = asyncio.get_running_loop()
    sinks = [await loop.create_datagram_endpoint(_Counter, local_addr=("127.0.0.1", 0)) for _ in range(2)]
    results.put(tuple(transport.get_extra_info("sockname")[1] for transport, _ in sinks))
    port = await asyncio.to_thread(commands.get)
    counts = {"WebSocket frames": 0, "controls sent": 0}
    async with connect(f"ws://127.0.0.1:{port}/", compression=None, proxy=None, max_queue=None) as client:
        json.loads(await client.recv())
        results.put("ready")

        async def read() -> None:
            async for message in client:
                counts["WebSocket frames"] += isinstance(message, bytes)

        async def send_controls() -> None:
            while True:
                await asyncio.sleep(CONTROL_EVERY_S)
                seed = counts["controls sent"]
                await client.send(
                    json.dumps(
                        {"type": "style", "name": "no-such-style"}
                        if seed % 5 == 4
                        else {"type": "variation", "seed": seed, "temperature": 0.5}
                    )
                )
                counts["controls sent"] += 1

        tasks = [asyncio.create_task(read()), asyncio.create_task(send_controls())]
        await asyncio.to_thread(commands.get)
        for task in tasks:
            task.cancel()
    (osc, osc_counter), (vmc, vmc_counter) = sinks
    counts.update(
        {
            "OSC frames": osc_counter.frames,
            "OSC datagrams": osc_counter.datagrams,
            "VMC datagrams": vmc_counter.datagrams,
        }
    )
    osc.close()
    vmc.close()
    results.put(counts)


@dataclass
class LongRunReport:
    """Figures of one endurance run."""

    audio_seconds: float
    wall_seconds: float
    frames: int
    expected_frames: int
    index_gaps: int
    nan_frames: int
    root_max_m: float
    root_mode: str
    rss: list[tuple[float, float]]
    published: dict[str, int]
    received: dict[str, int]
    controls: dict[str, int]
    latency_p99_ms: float
    recording_frames: int | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def rss_growth_mb(self) -> float:
        """RSS at the end minus RSS after the warm-up (the first 10% of the run, at least one sample)."""
        if len(self.rss) < 2:
            return 0.0
        warm = next((i for i, (t, _) in enumerate(self.rss) if t >= 0.1 * self.audio_seconds), 0)
        return self.rss[-1][1] - self.rss[warm][1]

    @property
    def dropped(self) -> int:
        """Frames the engine made but some publisher did not get, plus gaps in the frame indices."""
        return self.index_gaps + sum(self.frames - count for count in self.published.values())

    def passed(self) -> bool:
        """No NaN, RSS growth within bounds, no frame dropped by the engine, the root within its bounds."""
        root_ok = self.root_mode != "anchored" or self.root_max_m <= ANCHOR_RADIUS_M + 1e-6
        recorded = self.recording_frames is None or self.recording_frames == self.frames
        return (
            self.nan_frames == 0
            and self.rss_growth_mb <= MAX_RSS_GROWTH_MB
            and self.dropped == 0
            and self.frames >= self.expected_frames
            and root_ok
            and recorded
            and self.controls.get("dropped", 0) == 0
        )

    def text(self) -> str:
        """The printed report."""
        rss = [mb for _, mb in self.rss]
        lines = [
            f"{self.audio_seconds:.0f} s of looped audio in {self.wall_seconds:.0f} s "
            f"({self.frames / max(self.wall_seconds, 1e-9):.0f} fps), latency p99 {self.latency_p99_ms:.1f} ms",
            f"frames: {self.frames} made (expected >= {self.expected_frames}), index gaps {self.index_gaps}, "
            f"dropped by the engine {self.dropped}; published "
            + ", ".join(f"{k} {v}" for k, v in self.published.items()),
            f"NaN/inf frames: {self.nan_frames}",
            f"RSS: start {rss[0]:.1f} MB, after warm-up -> end growth {self.rss_growth_mb:+.1f} MB "
            f"(limit {MAX_RSS_GROWTH_MB:g}), max {max(rss):.1f} MB"
            if rss
            else "RSS: not sampled",
            f"root ({self.root_mode}): farthest {self.root_max_m:.3f} m from the origin (bound {ANCHOR_RADIUS_M} m)",
            "receivers: " + ", ".join(f"{k} {v}" for k, v in self.received.items()),
            "controls: " + ", ".join(f"{k} {v}" for k, v in self.controls.items()),
        ]
        if self.recording_frames is not None:
            lines.append(f"recording: {self.recording_frames} frames in the BVH")
        lines += self.notes
        lines.append(f"result: {'PASS' if self.passed() else 'FAIL'}")
        return "\n".join(lines)


def _free_tcp_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def run_long(
    model: str,
    wav: str,
    seconds: float = 3600.0,
    root: str = "anchored",
    record: str | None = None,
    status: bool = False,
) -> LongRunReport:
    """Stream `seconds` of looped `wav` in fast mode through every publisher and check every frame."""
    context = multiprocessing.get_context("spawn")
    commands, results = context.Queue(), context.Queue()
    receivers = context.Process(target=receiver_process, args=(commands, results), daemon=True)
    receivers.start()
    osc_port, vmc_port = results.get(timeout=120)
    options = SessionOptions(
        model=model,
        wav=wav,
        fast=True,
        loop=True,
        osc=f"127.0.0.1:{osc_port}",
        vmc=f"127.0.0.1:{vmc_port}",
        ws=f"127.0.0.1:{_free_tcp_port()}",
        record=record,
        root=root,
    )
    engine, _ = build_engine(options)
    publishers = list(engine.publishers)
    commands.put(next(p for p in publishers if isinstance(p, WebSocketServer)).port)
    if results.get(timeout=60) != "ready":
        raise RuntimeError("the receiver process could not connect")
    checks = FrameChecks()
    engine.publishers.append(checks)
    if not status:
        engine.status = None
    try:
        summary = engine.run(duration=seconds)
    finally:
        commands.put("stop")
    received = results.get(timeout=60)
    receivers.join(timeout=10)
    recording = read_bvh(record).num_frames if record and Path(record).is_file() else (0 if record else None)
    return LongRunReport(
        audio_seconds=summary.audio_seconds,
        wall_seconds=summary.wall_seconds,
        frames=summary.frames,
        expected_frames=int(seconds * engine.generator.fps),
        index_gaps=checks.gaps,
        nan_frames=checks.nan_frames,
        root_max_m=checks.root_max_m,
        root_mode=root,
        rss=checks.rss,
        published={type(p).__name__: _published(p) for p in publishers},
        received=received,
        controls={
            "sent": received["controls sent"],
            "applied": summary.controls_applied,
            "ignored": summary.controls_ignored
            + sum(p.stats.styles_refused for p in publishers if isinstance(p, WebSocketServer)),
            "dropped": summary.controls_dropped,
        },
        latency_p99_ms=summary.latency_p99_ms,
        recording_frames=recording,
        notes=summary.notes[-1:],
    )


def _published(publisher: object) -> int:
    """Frames a publisher handled: UDP publishers count sent frames, the WebSocket server published ones."""
    stats = publisher.stats  # type: ignore[attr-defined]
    return int(getattr(stats, "frames", getattr(stats, "frames_published", 0)))


def main(argv: list[str] | None = None) -> int:
    """Command line: run, print the report; exit 1 when a check failed."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="default", help="checkpoint (default: the shipped model)")
    parser.add_argument("--wav", required=True, help="speech to loop")
    parser.add_argument("--seconds", type=float, default=3600.0, help="seconds of audio to stream")
    parser.add_argument("--root", default="anchored", choices=("free", "anchored", "locked"))
    parser.add_argument("--record", help="also record the whole run as BVH here (about 2 MB per audio minute)")
    args = parser.parse_args(argv)
    from gesturecast.model.core.threads import set_threads

    set_threads(1)
    report = run_long(args.model, args.wav, args.seconds, args.root, args.record, status=True)
    print(report.text())
    return 0 if report.passed() else 1


if __name__ == "__main__":
    sys.exit(main())
