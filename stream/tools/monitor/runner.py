"""`gesturecast monitor`: receive a live stream (raw OSC, VMC or WebSocket), print a line a second about what
arrives and a summary on exit, and optionally write the plot; the parts it wires together live beside it."""

from __future__ import annotations

import collections
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from gesturecast.model.core.atomic import atomic_write
from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.core.png import encode_png
from gesturecast.stream.tools.monitor.frames import Assembler, FrameArrival, JointSelection
from gesturecast.stream.tools.monitor.osc_assembler import OscAssembler
from gesturecast.stream.tools.monitor.plot import plot_image
from gesturecast.stream.tools.monitor.receivers import Receiver, UdpReceiver, WsReceiver
from gesturecast.stream.tools.monitor.stats import MonitorStats, MonitorSummary
from gesturecast.stream.tools.monitor.vmc_assembler import VmcAssembler
from gesturecast.stream.tools.monitor.ws_assembler import WsAssembler
from gesturecast.stream.wire.addresses import DEFAULT_HOST, DEFAULT_PORTS, parse_hostport

TRANSPORTS = ("osc", "vmc", "ws")
DEFAULT_JOINTS = ("Head", "LeftHand", "RightHand")
PLOT_FRAMES = 30 * 600  # the plot keeps the most recent ten minutes at 30 fps


@dataclass
class MonitorOptions:
    """What `gesturecast monitor` was asked to do."""

    transport: str  # "osc", "vmc" or "ws"
    address: str = ""  # [HOST:]PORT for osc/vmc, a URL or [HOST:]PORT for ws; "" for the default
    duration: float | None = None  # wall seconds; None: until stopped
    idle: float | None = None  # stop after this many seconds without data (once data arrived)
    plot: str | None = None
    joints: tuple[str, ...] = DEFAULT_JOINTS
    fps: float = 30.0  # VMC: frame rate for turning /VMC/Ext/T into indices


def check_options(options: MonitorOptions) -> None:
    """Raise GesturecastError for options that cannot work, before anything is opened."""
    if options.transport not in TRANSPORTS:
        raise GesturecastError(f"transport must be one of {', '.join(TRANSPORTS)}, got {options.transport!r}")
    for name in ("duration", "idle"):
        value = getattr(options, name)
        if value is not None and not (math.isfinite(value) and value > 0):
            raise GesturecastError(f"--{name} must be a positive number of seconds, got {value}")
    if options.plot is not None:
        path = Path(options.plot)
        if path.suffix.lower() != ".png":
            raise InputFileError(path, "the plot is written as PNG: give a file name ending in .png")
        if not path.parent.is_dir():
            raise InputFileError(path, f"cannot write the plot: folder {path.parent} does not exist")
        if not [name for name in options.joints if name.strip()]:
            raise GesturecastError("--joints: name at least one joint to plot")


class Monitor:
    """Receives one stream, prints a line a second and a summary, and optionally writes the plot."""

    def __init__(self, options: MonitorOptions) -> None:
        check_options(options)
        self.options = options
        self.selection = JointSelection([n.strip() for n in options.joints if n.strip()]) if options.plot else None
        if options.transport == "osc":
            self.assembler: Assembler = OscAssembler(self.selection)
        elif options.transport == "vmc":
            self.assembler = VmcAssembler(self.selection, options.fps)
        else:
            self.assembler = WsAssembler(self.selection)
        self.receiver: Receiver = self._open_receiver(options)
        self.stats = MonitorStats()
        self._samples: collections.deque[tuple[float, np.ndarray]] = collections.deque(maxlen=PLOT_FRAMES)

    @staticmethod
    def _open_receiver(options: MonitorOptions) -> Receiver:
        """The UDP socket or WebSocket client for the options' transport."""
        if options.transport == "ws":
            return WsReceiver(options.address)
        host, port = parse_hostport(options.address, DEFAULT_HOST, DEFAULT_PORTS[options.transport])
        return UdpReceiver(host, port)

    def _take(self, frames: list[FrameArrival], first_arrival: float) -> None:
        """Count frames and keep their plot samples (x = stream time, else arrival time)."""
        for frame in frames:
            self.stats.add(frame)
            if frame.sample is not None:
                x = frame.time if math.isfinite(frame.time) else frame.arrival - first_arrival
                self._samples.append((x, frame.sample))

    def run(self, out: TextIO, stop: threading.Event | None = None) -> MonitorSummary:
        """Monitor until `duration`, `idle` or `stop`; print status lines to `out`; return the summary."""
        stop = stop or threading.Event()
        options = self.options
        started = time.monotonic()
        last_data, last_line, last_error, noted = math.nan, started, "", False
        try:
            while not stop.is_set():
                now = time.monotonic()
                if options.duration is not None and now - started >= options.duration:
                    break
                if options.idle is not None and now - last_data >= options.idle:
                    break
                for payload, arrival in self.receiver.receive(timeout=0.1):
                    last_data = arrival
                    self._take(self.assembler.feed(payload, arrival), started)
                if self.receiver.last_error != last_error:
                    last_error = self.receiver.last_error
                    if last_error:
                        print(f"monitor: {last_error}", file=out, flush=True)
                if self.selection is not None and self.selection.resolved and not noted:
                    noted = True
                    if self.selection.note():
                        print(f"monitor: {self.selection.note()}", file=out, flush=True)
                now = time.monotonic()
                if now - last_line >= 1.0:
                    line = self.stats.window_line(now - started, now - last_line, self.assembler.transport)
                    face = self.assembler.face.text()
                    print(f"{line}  {face}" if face else line, file=out, flush=True)
                    last_line = now
            for payload, arrival in self.receiver.receive(timeout=0.0):  # what arrived while stopping
                self._take(self.assembler.feed(payload, arrival), started)
        finally:
            self.receiver.close()
        self._take(self.assembler.flush(time.monotonic()), started)
        summary = self._summary(time.monotonic() - started)
        if options.plot is not None:
            try:
                summary.notes.append(self._write_plot(Path(options.plot)))
            except GesturecastError as exc:
                summary.plot_error = str(exc)
        return summary

    def _summary(self, seconds: float) -> MonitorSummary:
        """The stats' summary with the assembler's counters and names."""
        summary = self.stats.summary(self.assembler.transport, self.receiver.address, seconds)
        summary.undecodable, summary.foreign = self.assembler.undecodable, self.assembler.foreign
        summary.names, summary.style = self.assembler.names, self.assembler.style
        return summary

    def _write_plot(self, path: Path) -> str:
        """Write the PNG of the selected joints; return a line saying so, or raise GesturecastError saying why not."""
        if self.selection is None or not self.selection.names:
            wanted = ", ".join(self.selection.requested) if self.selection else ""
            note = self.selection.note() if self.selection is not None else ""
            raise GesturecastError(
                f"no plot written: none of the joints {wanted} arrived" + (f" ({note})" if note else "")
            )
        if not self._samples:
            raise GesturecastError(f"no plot written: no complete frame carried {', '.join(self.selection.names)}")
        times = np.array([x for x, _ in self._samples])
        positions = self.assembler.plot_positions(np.stack([sample for _, sample in self._samples]))
        title = f"{self.assembler.transport} {self.receiver.address}: world positions (m) over stream time (s)"
        image = plot_image(times, positions, self.selection.names, title)
        try:
            with atomic_write(path, "wb") as handle:
                handle.write(encode_png(image))
        except OSError as exc:
            raise InputFileError(path, f"cannot write the plot: {exc.strerror or exc}") from None
        return f"plot of {', '.join(self.selection.names)} ({len(times)} frames) written to {path}"
