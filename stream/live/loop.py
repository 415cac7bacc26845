"""The one frame loop of `gesturecast stream`, for one avatar or many: every avatar is an Engine (source,
publishers, recorder, controls, pacing) whose generator is a lane of the BatchedGenerator of its step backend,
so a single stream is a batch of one and N avatars of one model take one network call per frame.

Per pass: one read per source (blocking briefly when only one avatar runs), features extracted together per
batch, then every batch steps while it is ready, or as soon as its oldest queued frame has waited one frame
period (the avatars without audio are held so the others go on). Avatars join and leave between passes;
one whose source ended (all its frames published) or that reached `duration` leaves by itself. A pose that is
not finite is never published (Engine.publish holds the last good one) and its lane's network state is restarted.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from gesturecast.stream.live.batched import BatchedGenerator
from gesturecast.stream.live.engine import Engine, RunSummary, fill_many
from gesturecast.stream.live.sources import AudioBlock
from gesturecast.stream.live.streaming_generator import Pose

#: How long the read of a lone avatar's source may wait for audio (s); with several, reads never wait.
SOLO_WAIT_S = 0.1
#: How long a pass sleeps when several avatars (or none) run and no source had audio and nothing stepped (s).
IDLE_SLEEP_S = 0.002


@dataclass
class _Member:
    """A running avatar: its engine, the batch stepping its lane, and the arrival times of its frames that
    are queued in the batch but not stepped yet."""

    engine: Engine
    batch: BatchedGenerator
    arrivals: deque[float] = field(default_factory=deque)


class FrameLoop:
    """Runs engines until stopped; `join` and `leave` change the running set between passes.

    `duration`: each avatar leaves after that many seconds of its audio. The run ends when stopped, or once
    every avatar has left and at least one of them ended by itself (an empty loop keeps waiting for joins).
    """

    def __init__(self, duration: float | None = None) -> None:
        self.duration = duration
        self._members: dict[str, _Member] = {}
        self._batches: dict[int, BatchedGenerator] = {}
        self.summaries: dict[str, RunSummary] = {}
        self._ended_any = False

    @property
    def names(self) -> tuple[str, ...]:
        """The running avatars."""
        return tuple(self._members)

    def engine(self, name: str) -> Engine:
        """The engine of running avatar `name`."""
        return self._members[name].engine

    def batch_of(self, name: str) -> BatchedGenerator:
        """The batched generator stepping avatar `name`."""
        return self._members[name].batch

    def join(self, name: str, engine: Engine) -> None:
        """Add an engine whose generator has heard no audio, as a fresh row of the batch of its step backend
        (one batch per backend object: avatars that share one are stepped together). On failure the engine
        is closed, so nothing it opened outlives a join that did not happen."""
        try:
            backend = engine.generator.backend
            batch = self._batches.get(id(backend))
            if batch is None:
                batch = self._batches[id(backend)] = BatchedGenerator(engine.generator.model, backend)
            batch.add(name, engine.generator)
        except BaseException:
            engine.close()
            raise
        engine.start()
        self._members[name] = _Member(engine, batch)

    def leave(self, name: str) -> RunSummary:
        """Remove a running avatar: free its batch row, close its source, publishers and recorder."""
        member = self._members.pop(name)
        member.batch.remove(name)
        summary = member.engine.finish()
        self.summaries[name] = summary
        return summary

    def close(self) -> None:
        """Let every avatar leave."""
        for name in list(self._members):
            self.leave(name)

    def run(
        self, stop: threading.Event | None = None, between: Callable[[], None] | None = None
    ) -> dict[str, RunSummary]:
        """Pass after pass until the run ends; `between` runs before each pass (it may join and leave).
        Returns each avatar's summary; every avatar has left when it returns."""
        stop = stop or threading.Event()
        try:
            while not stop.is_set():
                if between is not None:
                    between()
                busy = self._read_sources()
                busy = self._step_batches() or busy
                self._retire_ended()
                if not self._members and self._ended_any:
                    break
                now = time.monotonic()
                for member in self._members.values():
                    member.engine.report_progress(now)
                if not busy and len(self._members) != 1:
                    time.sleep(IDLE_SLEEP_S)
        finally:
            self.close()
        return self.summaries

    def _read_sources(self) -> bool:
        """One read per avatar; its queued controls are applied when its audio comes, and the features are
        extracted together for the avatars of one batch. True if any audio came."""
        heard: dict[BatchedGenerator, dict[str, AudioBlock]] = {}
        timeout = SOLO_WAIT_S if len(self._members) == 1 else 0.0
        for name, member in self._members.items():
            block = member.engine.source.read(timeout=timeout)
            if block is not None:
                member.engine.heard(block)
                heard.setdefault(member.batch, {})[name] = block
        for batch, blocks in heard.items():
            counts = batch.push_many({name: block.samples for name, block in blocks.items()})
            for name, block in blocks.items():
                self._members[name].arrivals.extend([block.arrival_time] * counts[name])
        return bool(heard)

    def _step_batches(self) -> bool:
        """Step every batch that is ready (every frame all its avatars have audio for, decoded together), or whose
        oldest queued frame waited a frame period (holding the avatars without audio); publish the poses in frame
        order. True if anything was stepped."""
        stepped = False
        for batch in self._batches.values():
            while batch.names:
                if batch.ready():
                    for poses in batch.step_ready():
                        self._publish(poses)
                else:
                    queued = [self._members[n].arrivals[0] for n in batch.names if self._members[n].arrivals]
                    if not queued or time.monotonic() - min(queued) < 1.0 / batch.model.fps:
                        break
                    self._publish(batch.step(hold_missing=True))
                stepped = True
        return stepped

    def _publish(self, poses: dict[str, Pose]) -> None:
        """Fill one step's poses into their frames (shared retargeters in one call) and publish them in the
        order their paced slots come; an avatar that reached `duration` leaves at once."""
        poses = {name: pose for name, pose in poses.items() if name in self._members}  # left within a block
        members = [self._members[name] for name in poses]
        frames = fill_many([member.engine for member in members], list(poses.values()))
        slots = sorted(zip(poses, members, poses.values(), frames), key=lambda item: item[1].engine.slot(item[2].index))
        for name, member, pose, frame in slots:
            if not member.engine.publish(pose, frame, member.arrivals.popleft()):
                member.batch.restart(name)  # a non-finite pose: its lane's network state starts afresh
            if self.duration is not None and pose.time >= self.duration:
                self.leave(name)
                self._ended_any = True

    def _retire_ended(self) -> None:
        """Avatars whose source ended and whose frames are all published leave."""
        for name, member in list(self._members.items()):
            if member.engine.source.ended and not member.batch.pending(name):
                self.leave(name)
                self._ended_any = True
