"""One avatar's end of the frame loop (loop.py): its source, generator lane, publishers, recorder and controls.
Each pose is filled into one preallocated Frame (metres, humanoid rotations), held until its slot on a steady
1/fps clock when paced, and handed to every publisher and the recorder; latency is measured from the audio's
arrival to the moment the frame's datagrams have left. Control messages from clients arrive through a bounded
queue, or are polled from control sources (the OSC control input) without blocking, and are applied between
blocks, so nothing outside the loop ever touches the generator."""

from __future__ import annotations

import queue
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Literal, Protocol, TextIO

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.geometry.retarget import Retargeter
from gesturecast.model.geometry.units import metres_per_unit
from gesturecast.stream.live.face import LiveFace
from gesturecast.stream.live.face_track import FaceTrack
from gesturecast.stream.live.hands import FINGER_REST_OFFSETS, LiveHands
from gesturecast.stream.live.recorder import BvhRecorder
from gesturecast.stream.live.sources import AudioBlock, AudioSource
from gesturecast.stream.live.streaming_generator import Pose, StreamingGenerator
from gesturecast.stream.wire.frame import Frame, StreamInfo, allocate_frame
from gesturecast.stream.wire.ws_protocol import (
    BlendControl,
    Control,
    EnergyControl,
    GazeControl,
    MouthGainControl,
    PauseControl,
    StyleControl,
    VariationControl,
)

LATENCY_WINDOW = 1024
CONTROL_QUEUE = 64
#: Real-time pacing: frame k leaves at t0 + k/fps + PACE_DELAY_S, where t0 is the wall time of audio sample 0.
#: A frame's audio is complete at most one STFT hop (12.5 ms) after k/fps and arrives in blocks (10 ms), so
#: 30 ms covers that plus the frame's compute and keeps the send interval steady at 1/fps.
PACE_DELAY_S = 0.030
#: How fast the estimate of t0 may move later (s per s of audio), so a slow audio clock cannot accumulate lateness.
PACE_DRIFT = 0.001
NOTED_CONTROL_ERRORS = 10  # ignored controls described in the summary; later ones are only counted
#: How often the progress line is rewritten (s).
STATUS_PERIOD_S = 0.5
#: The name of an engine that runs alone (`Engine.run`) in its frame loop.
SOLO = "stream"


def _sleep_until(deadline: float) -> None:
    """Sleep until time.monotonic() reaches `deadline` (returns at once when it has passed)."""
    delay = deadline - time.monotonic()
    if delay > 0:
        time.sleep(delay)


class Publisher(Protocol):
    """What the engine needs of a publisher (OSC, VMC, WebSocket)."""

    def publish(self, frame: Frame) -> None: ...

    def close(self) -> None: ...


class ControlSource(Protocol):
    """Controls the frame loop reads itself (the OSC control input): `poll` returns what came, never blocks."""

    def poll(self) -> list[Control]: ...

    def close(self) -> None: ...


class ControlInbox:
    """Control messages from client threads to the frame loop: bounded, never blocks the sender."""

    def __init__(self, size: int = CONTROL_QUEUE) -> None:
        self._queue: queue.Queue[Control] = queue.Queue(maxsize=size)
        self.dropped = 0

    def submit(self, control: Control) -> None:
        """Queue a control (thread-safe); dropped and counted when the queue is full."""
        try:
            self._queue.put_nowait(control)
        except queue.Full:
            self.dropped += 1

    def drain(self) -> list[Control]:
        """Everything queued so far, oldest first."""
        items = []
        while True:
            try:
                items.append(self._queue.get_nowait())
            except queue.Empty:
                return items


class LatencyStats:
    """Per-frame latencies (ms) in a fixed ring of the most recent LATENCY_WINDOW frames."""

    def __init__(self, window: int = LATENCY_WINDOW) -> None:
        self._ring = np.zeros(window)
        self.count = 0

    def add(self, value_ms: float) -> None:
        """Record one frame's latency."""
        self._ring[self.count % len(self._ring)] = value_ms
        self.count += 1

    def percentiles(self) -> tuple[float, float]:
        """(p50, p99) over the window, NaN before the first frame."""
        if self.count == 0:
            return float("nan"), float("nan")
        values = self._ring[: min(self.count, len(self._ring))]
        p50, p99 = np.percentile(values, [50, 99])
        return float(p50), float(p99)


@dataclass
class RunSummary:
    """What the engine reports on exit."""

    frames: int = 0
    first_frame_at: float = float("nan")
    audio_seconds: float = 0.0
    wall_seconds: float = 0.0
    latency_p50_ms: float = float("nan")
    latency_p99_ms: float = float("nan")
    controls_applied: int = 0
    controls_dropped: int = 0
    controls_ignored: int = 0
    nonfinite_frames: int = 0  # poses with NaN or infinite values, replaced by the last good one
    notes: list[str] = field(default_factory=list)
    recording_incomplete: bool = False  # --record lost frames (a full disk): the command exits non-zero

    def text(self) -> str:
        """The summary printed when the stream ends."""
        fps = self.frames / self.wall_seconds if self.wall_seconds > 0 else 0.0
        lines = [
            f"streamed {self.frames} frames ({self.audio_seconds:.1f} s of audio) in {self.wall_seconds:.1f} s "
            f"({fps:.1f} fps); latency p50 {self.latency_p50_ms:.1f} ms, p99 {self.latency_p99_ms:.1f} ms"
        ]
        if self.controls_ignored > NOTED_CONTROL_ERRORS:
            lines.append(f"ignored {self.controls_ignored} control messages in all")
        if self.nonfinite_frames:
            lines.append(f"held the last good pose for {self.nonfinite_frames} non-finite frames")
        return "\n".join(lines + self.notes)


class Engine:
    """One avatar: source -> generator -> frame -> publishers (+ recorder); stepped by a FrameLoop."""

    def __init__(
        self,
        source: AudioSource,
        generator: StreamingGenerator,
        info: StreamInfo,
        publishers: list[Publisher],
        retargeter: Retargeter | None = None,
        recorder: BvhRecorder | None = None,
        inbox: ControlInbox | None = None,
        status: TextIO | None | Literal["stderr"] = "stderr",
        pace: bool = False,
        progress: bool = True,
        face: LiveFace | None = None,
        face_track: FaceTrack | None = None,
        control_sources: Sequence[ControlSource] = (),
        hands: LiveHands | None = None,
    ) -> None:
        """`status`: where the progress line and a recording failure go ("stderr": sys.stderr as it is when the
        engine is made); `progress`: whether the progress line is printed there (one avatar of many: not).
        `pace`: hold each frame until its slot on a steady 1/fps clock (real-time sources), see PACE_DELAY_S.
        `face`: computes each frame's face when `info` has face channels (default: a LiveFace of seed 0);
        `face_track`: records it beside the recording. `control_sources` are polled for controls with the inbox
        (the engine closes them). `hands`: poses each frame's fingers when `info` has procedural fingers (default:
        LiveHands of seed 0 on the retargeter's arms)."""
        self.source, self.generator, self.info = source, generator, info
        self.publishers, self.retargeter, self.recorder = publishers, retargeter, recorder
        self.face = (face or LiveFace(generator.fps)) if info.face else None
        self.face_track = face_track if self.face is not None else None
        self.status = sys.stderr if status == "stderr" else status
        self.progress = progress
        self.frame = allocate_frame(info)
        self.scale = metres_per_unit(generator.model.skeleton.units)
        self.latency = LatencyStats()
        self.inbox = inbox or ControlInbox()
        self.control_sources = list(control_sources)
        self.summary = RunSummary()
        if retargeter is not None:
            self.frame.humanoid_positions[:] = retargeter.rest_positions
        self.hands = None
        if info.fingers:
            self.hands = hands or LiveHands.for_retargeter(retargeter, generator.fps)
            self.frame.finger_positions[:] = FINGER_REST_OFFSETS
        self._in_root = np.zeros((len(generator.model.skeleton.names), 4))
        self._good: Pose | None = None  # the last finite pose published
        self.pace = pace
        self._origin: float | None = None
        self._started = self._last_status = time.monotonic()

    def apply_controls(self) -> None:
        """Apply the control messages queued since the last call (called by the frame loop between blocks)."""
        controls = self.inbox.drain()
        for source in self.control_sources:
            controls += source.poll()
        for control in controls:
            try:
                if isinstance(control, StyleControl):
                    self.generator.set_style(self._known(control.name))
                elif isinstance(control, BlendControl):
                    self.generator.set_style(self.frame.style, blend=[(self._known(control.name), control.weight)])
                elif isinstance(control, VariationControl):
                    self.generator.vary(control.seed, control.temperature)
                elif isinstance(control, PauseControl):
                    self.generator.set_paused(control.paused)
                elif isinstance(control, EnergyControl):
                    self.generator.set_energy(control.value)
                elif isinstance(control, (MouthGainControl, GazeControl)):
                    if self.face is None:
                        raise GesturecastError("this stream sends no face")
                    if isinstance(control, GazeControl):
                        self.face.set_gaze(control.x, control.y)
                    else:
                        self.face.set_mouth_gain(control.value)
                self.summary.controls_applied += 1
            except Exception as exc:  # a control naming an unknown style must not stop the stream
                self.summary.controls_ignored += 1
                if self.summary.controls_ignored <= NOTED_CONTROL_ERRORS:
                    self.summary.notes.append(f"ignored control {control}: {exc}")

    def _known(self, name: str) -> str:
        """`name` if it is one of the stream's styles, else GesturecastError (never a file path to open)."""
        if name not in self.info.styles:
            raise GesturecastError("unknown style: not one of the stream's styles")
        return name

    def fill(self, pose: Pose) -> Frame:
        """Copy a pose into the preallocated frame (metres; humanoid bones relative to the root)."""
        frame = self._copy(pose)
        if self.retargeter is not None:
            self._retarget(pose)
        return frame

    def _retarget(self, pose: Pose) -> None:
        """The humanoid bones of `fill`, into the frame (VMC's Root/Pos carries the root; the Hips bone is
        expressed relative to it)."""
        local = self._in_root
        local[:] = pose.local_rotations
        local[0] = pose.base_rotation
        self.retargeter.retarget(local, pose.base_position, out_rotations=self.frame.humanoid_rotations)

    def _copy(self, pose: Pose) -> Frame:
        """The part of `fill` before retargeting: the pose's own arrays into the frame, in metres."""
        frame, s = self.frame, self.scale
        frame.index, frame.time = pose.index, pose.time
        frame.root_position[:] = pose.root_position * s
        frame.root_rotation[:] = pose.root_rotation
        frame.local_rotations[:] = pose.local_rotations
        frame.world_positions[:] = pose.world_positions * s
        frame.audio_level, frame.style = pose.audio_level, pose.style
        if self.face is not None:
            self.face.fill(pose.index, frame.face)
        if self.hands is not None:
            self.hands.fill(frame.world_positions, frame.finger_rotations)
        return frame

    def run(self, duration: float | None = None, stop: threading.Event | None = None) -> RunSummary:
        """Stream this engine alone (a frame loop of one) until the source ends, `duration` seconds of audio
        have been streamed, or `stop` is set."""
        from gesturecast.stream.live.loop import FrameLoop  # the loop drives engines, so it imports this module

        loop = FrameLoop(duration)
        loop.join(SOLO, self)
        return loop.run(stop)[SOLO]

    def start(self) -> None:
        """Note the start of the run (the frame loop calls it when the engine joins)."""
        self._started = self._last_status = time.monotonic()

    def heard(self, block: AudioBlock) -> None:
        """A block of audio came (before its samples reach the generator): apply the queued controls, and on a
        paced engine move the estimate of when its sample 0 was heard."""
        self.apply_controls()
        if self.face is not None:
            self.face.hear(block.samples)
        if self.pace:
            self._track_origin(block)

    def slot(self, index: int) -> float:
        """When frame `index` may leave on a paced engine (time.monotonic()); -inf when the engine is not paced."""
        if not self.pace:
            return float("-inf")
        return self._origin + index / self.generator.fps + PACE_DELAY_S

    def publish(self, pose: Pose, frame: Frame, arrival: float) -> bool:
        """Hand a pose, filled into `frame`, to every publisher (at its slot when paced) and the recorder, and
        count it; `arrival` is when the audio that completed it arrived (its latency is measured from there).
        False when the pose was not finite: the last good pose went out in its place, and the caller must restart
        the lane's network state (the generator's own motion is restarted here)."""
        finite = _finite(pose, frame)
        if finite:
            self._good = pose
        else:
            pose = self._hold_good(pose, frame)
        if self.pace:
            _sleep_until(self.slot(pose.index))
        for publisher in self.publishers:
            publisher.publish(frame)
        self.latency.add((time.monotonic() - arrival) * 1000.0)
        if self.recorder is not None:
            self._record(pose)
        if self.summary.frames == 0:
            self.summary.first_frame_at = time.monotonic()
        self.summary.frames += 1
        self.summary.audio_seconds = pose.time
        return finite

    def _hold_good(self, bad: Pose, frame: Frame) -> Pose:
        """The last good pose (the rest pose before the first) stamped as `bad`'s frame and filled into `frame`;
        the first time, one line on `status`; each time counted and the generator's motion restarted."""
        self.summary.nonfinite_frames += 1
        if self.summary.nonfinite_frames == 1 and self.status is not None:
            self.status.write(
                f"\nframe {bad.index}: the model produced NaN or infinite values; holding the last "
                "good pose and restarting the motion (later ones are only counted)\n"
            )
            self.status.flush()
        self.generator.restart_motion(self._good)
        good = self._good if self._good is not None else self.generator.held_pose(bad.index, bad.audio_level)
        pose = replace(good, index=bad.index, time=bad.time, audio_level=bad.audio_level, style=bad.style)
        self.fill(pose)
        return pose

    def report_progress(self, now: float) -> None:
        """The progress line on `status`, at most every STATUS_PERIOD_S (not when `progress` is off)."""
        if self.status is None or not self.progress or now - self._last_status < STATUS_PERIOD_S:
            return
        self._last_status = now
        self._print_status(now - self._started)

    def finish(self) -> RunSummary:
        """Complete the summary (wall time since `start`, latency, dropped controls) and close everything."""
        self.summary.wall_seconds = time.monotonic() - self._started
        self.summary.latency_p50_ms, self.summary.latency_p99_ms = self.latency.percentiles()
        self.summary.controls_dropped = self.inbox.dropped
        self.close()
        return self.summary

    def _track_origin(self, block: AudioBlock) -> None:
        """Estimate the wall time of audio sample 0 from a block's arrival (earliest seen, drifting later slowly)."""
        rate = self.source.sample_rate
        estimate = block.arrival_time - block.end_sample / rate
        if self._origin is None or estimate < self._origin:
            self._origin = estimate
        else:
            self._origin = min(estimate, self._origin + PACE_DRIFT * len(block.samples) / rate)

    def _record(self, pose: Pose) -> None:
        """Append a pose to the recording; its first failure (a full disk) is reported at once, the stream goes on."""
        failed_before = self.recorder.error is not None
        self.recorder.add(pose.local_rotations, pose.local_positions, self.frame.finger_rotations)
        if self.face_track is not None:
            self.face_track.add(pose.index, pose.time, self.frame.face)
        if not failed_before and self.recorder.error is not None and self.status is not None:
            self.status.write(f"\n{self.recorder.error}; the live stream continues\n")
            self.status.flush()

    def _print_status(self, elapsed: float) -> None:
        p50, p99 = self.latency.percentiles()
        fps = self.summary.frames / elapsed if elapsed > 0 else 0.0
        line = (
            f"frame {self.summary.frames}  {fps:5.1f} fps  latency p50 {p50:5.1f} ms p99 {p99:5.1f} ms  "
            f"style {self.frame.style}"
        )
        extra = [getattr(p, "status_text", lambda: "")() for p in self.publishers]
        line += "".join(f"  {e}" for e in extra if e)
        if self.status.isatty():
            self.status.write("\r" + line[:160].ljust(160))
        elif int(elapsed) % 5 == 0:
            self.status.write(line + "\n")
        self.status.flush()

    def close(self) -> None:
        """Close publishers, the recorder and the source (each once, errors noted, never raised)."""
        if self.status is not None and self.progress and self.status.isatty():
            self.status.write("\n")
        for publisher in self.publishers:
            publisher.close()
        self.publishers = []
        for source in self.control_sources:
            source.close()
        self.control_sources = []
        if self.recorder is not None:
            self.recorder.close()
            if not self.recorder.complete:
                self.summary.notes.append(self.recorder.error)
                self.summary.recording_incomplete = True
            else:
                self.summary.notes.append(f"recorded {self.recorder.frames} frames to {self.recorder.path}")
            self.recorder = None
        if self.face_track is not None:
            track, self.face_track = self.face_track, None
            track.close()
            self.summary.recording_incomplete |= track.error is not None
            self.summary.notes.append(track.error or f"recorded the face of {track.frames} frames to {track.path}")
        self.source.close()


def _finite(pose: Pose, frame: Frame) -> bool:
    """Whether everything published or recorded of a frame is finite (a sum is NaN or inf if any element is)."""
    arrays = (
        frame.root_position,
        frame.root_rotation,
        frame.local_rotations,
        frame.world_positions,
        frame.humanoid_rotations,
        pose.local_positions,
    )
    return all(np.isfinite(np.sum(array)) for array in arrays) and np.isfinite(pose.audio_level)


def fill_many(engines: Sequence[Engine], poses: Sequence[Pose]) -> list[Frame]:
    """`Engine.fill` of one pose per engine, retargeting the engines that share one Retargeter in one batched call
    (many avatars of one model in one process: a call per avatar costs more than the arithmetic)."""
    frames = [engine._copy(pose) for engine, pose in zip(engines, poses)]
    groups: dict[int, list[int]] = {}
    for k, engine in enumerate(engines):
        if engine.retargeter is not None:
            groups.setdefault(id(engine.retargeter), []).append(k)
    for rows in groups.values():
        if len(rows) == 1:  # alone on its retargeter (a single stream): the unbatched call costs less
            engines[rows[0]]._retarget(poses[rows[0]])
            continue
        local = np.stack([poses[k].local_rotations for k in rows])
        local[:, 0] = [poses[k].base_rotation for k in rows]
        base = np.stack([poses[k].base_position for k in rows])
        rotations, _ = engines[rows[0]].retargeter.retarget(local, base)
        for row, k in enumerate(rows):
            frames[k].humanoid_rotations[:] = rotations[row]
    return frames
