"""B live streams of one model stepped in ONE network call per frame (many avatars in one process:
`gesturecast stream --avatars`, docs/avatars.md).

Each stream keeps its own StreamingGenerator as a *lane*: audio features, style crossfade and root modes
stay per stream (`listen`, `advance_style`); the network step is shared, on one state of batch B whose
row r belongs to lane r, and so is pose decoding (`decode_streams`: one batch of FK for all lanes; `step_ready`
steps every frame all lanes have audio for and decodes them all in one batch, `decode_frames`).

Joining: a joiner's row is a fresh batch-1 state concatenated onto the batch. The speech encoder's ring
buffers share one write position across the batch (networks.ConvState.pos); a fresh ring holds only
zeros, and an all-zero ring reads the same at every position, so the joiner is aligned to the batch's
position with nothing to copy. Leaving drops the row (later rows move up). Holding: a lane that has no
audio for this frame yet can be held while the others step: its rows are restored afterwards and its
ring buffers rolled by one slot, so its ring reads as if the shared position had not moved for it.
Rows never mix, so every stream's poses equal those of running it alone (to float rounding). A batch of one
(a single `gesturecast stream`) takes any step backend, onnxruntime's too: only a second row needs a StreamState.
"""

from __future__ import annotations

import dataclasses
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gesturecast.model.core.arrays import namespace
from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.inference.backends import StepBackend, make_step_backend
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.nets.states import ConvState, StreamState, is_leaf
from gesturecast.stream.live.streaming_generator import (
    Pose,
    StreamingGenerator,
    decode_frames,
    decode_streams,
    listen_many,
)

#: The most frames `BatchedGenerator.step_ready` steps before decoding (a --fast replay's block is 16).
BLOCK_MAX = 32


def _zip_leaves(fn: Callable[..., Any], dims: Any, *states: Any) -> Any:
    """Rebuild a state from `fn(dim, *leaves)` over parallel array leaves (numpy or torch); `dims` is the tree of
    batch dims (see `batch_dims`), other leaves (ring positions) are taken from the first state."""
    first = states[0]
    if is_leaf(first):
        return fn(dims, *states)
    if isinstance(first, StreamState):
        return type(first)(
            **{
                f.name: _zip_leaves(fn, getattr(dims, f.name, None), *(getattr(s, f.name) for s in states))
                for f in dataclasses.fields(first)
            }
        )
    return first


def batch_dims(one: StreamState, two: StreamState) -> Any:
    """The batch dimension of every tensor of a state, found by comparing the same state at batch 1 and 2
    (so it holds for any StreamState: the conv rings are batch-first, the GRU hiddens batch-second)."""

    def dim(_: Any, a: Any, b: Any) -> int:
        differing = [d for d in range(a.ndim) if a.shape[d] != b.shape[d]]
        if len(differing) != 1:
            raise GesturecastError(f"cannot find the batch dimension of a state tensor of shape {tuple(a.shape)}")
        return differing[0]

    return _zip_leaves(dim, None, one, two)


def concat_rows(state: StreamState, joiner: StreamState, dims: Any) -> StreamState:
    """`state` with the rows of a fresh `joiner` state appended (its ring positions are the batch's)."""
    return _zip_leaves(lambda d, a, b: namespace(a).concat([a, b], axis=d), dims, state, joiner)


def _at(dim: int, rows: Any) -> tuple[Any, ...]:
    """The index that picks `rows` along axis `dim` (of a numpy array or a torch tensor alike)."""
    return (slice(None),) * dim + (rows,)


def take_rows(state: StreamState, rows: Sequence[int], dims: Any) -> StreamState:
    """The state of the streams in `rows` only, in that order (new arrays)."""
    index = np.asarray(list(rows), dtype=np.int64)
    return _zip_leaves(lambda d, a: a[_at(d, index)], dims, state)


def set_rows(state: StreamState, rows: Sequence[int], source: StreamState, dims: Any) -> None:
    """Overwrite the rows `rows` of `state` in place with the rows of `source` (a state of len(rows) streams)."""
    index = np.asarray(list(rows), dtype=np.int64)

    def copy(d: int, a: Any, b: Any) -> Any:
        a[_at(d, index)] = b
        return a

    _zip_leaves(copy, dims, state, source)


def hold_rows(stepped: StreamState, before: StreamState, rows: Sequence[int], dims: Any) -> None:
    """Undo one step for `rows` in place: their arrays back to `before` (a clone taken before the step)
    and their conv rings rolled by one slot, because the shared ring position has advanced past them."""
    index = np.asarray(list(rows), dtype=np.int64)
    if isinstance(stepped, ConvState):
        saved = before.buffer[_at(dims.buffer, index)]
        rolled = np.roll(np.arange(saved.shape[-1]), 1)  # slot i takes slot i - 1
        stepped.buffer[_at(dims.buffer, index)] = saved[..., rolled]
        return
    for field in dataclasses.fields(stepped):
        value, old, dim = getattr(stepped, field.name), getattr(before, field.name), getattr(dims, field.name)
        if is_leaf(value):
            value[_at(dim, index)] = old[_at(dim, index)]
        elif isinstance(value, StreamState):
            hold_rows(value, old, rows, dim)


@dataclass
class _Lane:
    """One stream of the batch: its generator (features, style, decoding) and its frames not yet stepped."""

    generator: StreamingGenerator
    pending: deque[tuple[int, np.ndarray, float]]


class BatchedGenerator:
    """Many streams of one model, keyed by name; `push` audio per stream, `step` all ready ones at once.

    `backend` is the step backend shared by every lane (numpy fp32 by default, or torch fp32 or int8: see
    `make_step_backend`); the lanes' own states are not used. More than one stream needs a backend whose state is
    a StreamState (not onnxruntime's). Deterministic: each stream's poses equal its StreamingGenerator's.
    """

    def __init__(self, model: PretrainedModel, backend: StepBackend | None = None) -> None:
        self.model = model
        self.backend: StepBackend = make_step_backend(model) if backend is None else backend
        self._dims: Any = None
        self._lanes: dict[str, _Lane] = {}
        self._state: Any = None
        self._embeddings = np.zeros((0, model.numpy_model.cond_dim), np.float32)  # each row's FiLM condition
        self.step_seconds: deque[float] = deque(maxlen=1024)

    @property
    def names(self) -> tuple[str, ...]:
        """The streams in row order."""
        return tuple(self._lanes)

    def generator(self, name: str) -> StreamingGenerator:
        """The lane of stream `name` (for style, variation and pause controls)."""
        return self._lane(name).generator

    def pending(self, name: str) -> int:
        """How many frames of stream `name` have audio features but are not stepped yet."""
        return len(self._lane(name).pending)

    def add(self, name: str, generator: StreamingGenerator) -> None:
        """Join a stream whose generator has heard no audio yet: a fresh state row, at the end of the batch."""
        if name in self._lanes:
            raise GesturecastError(f"a stream named {name!r} is already running")
        if generator.model is not self.model:
            raise GesturecastError(f"stream {name!r} uses another model than this batch")
        embedding = generator.current_condition
        fresh = self.backend.init_state(1, embedding, self.model.initial_pose())
        self._state = fresh if self._state is None else concat_rows(self._state, fresh, self._batch_dims())
        self._embeddings = np.concatenate([self._embeddings, embedding.reshape(1, -1)])
        self._lanes[name] = _Lane(generator, deque())

    def remove(self, name: str) -> StreamingGenerator:
        """Leave: drop the stream's row (its pending frames are discarded); returns its generator."""
        lane = self._lane(name)
        keep = [row for row, other in enumerate(self._lanes) if other != name]
        del self._lanes[name]
        self._state = take_rows(self._state, keep, self._dims) if keep else None
        self._embeddings = self._embeddings[keep]
        return lane.generator

    def restart(self, name: str) -> None:
        """Give stream `name` a fresh network state row (after a non-finite pose; see StreamingGenerator.
        restart_motion): a fresh ring reads alike at every position, so it needs no alignment."""
        embedding = self._lane(name).generator.current_condition
        row = list(self._lanes).index(name)
        self._embeddings[row] = embedding
        fresh = self.backend.init_state(1, embedding, self.model.initial_pose())
        if len(self._lanes) == 1:
            self._state = fresh
            return
        set_rows(self._state, [row], fresh, self._batch_dims())

    def push(self, name: str, samples: np.ndarray) -> int:
        """Feed stream `name` 16 kHz mono samples (feature extraction only); returns how many frames it queued."""
        return self.push_many({name: samples})[name]

    def push_many(self, samples: dict[str, np.ndarray]) -> dict[str, int]:
        """`push` for several streams at once, their features extracted together (one FFT, one normalisation);
        returns how many frames each queued."""
        lanes = [self._lane(name) for name in samples]
        heard = listen_many([lane.generator for lane in lanes], list(samples.values()))
        for lane, (first, feats, levels) in zip(lanes, heard):
            lane.pending.extend(zip(range(first, first + feats.shape[0]), feats, levels.tolist()))
        return {name: feats.shape[0] for name, (_, feats, _) in zip(samples, heard)}

    def ready(self) -> bool:
        """Whether every stream has its next frame's audio (the lockstep condition of `step`)."""
        return bool(self._lanes) and all(lane.pending for lane in self._lanes.values())

    def step(self, hold_missing: bool = False) -> dict[str, Pose]:
        """One batched network step: each stream with a pending frame gets its next Pose. Without
        `hold_missing` every stream must be ready; with it, streams without audio are held (unchanged)."""
        lanes = list(self._lanes.values())
        missing = [row for row, lane in enumerate(lanes) if not lane.pending]
        if not lanes or len(missing) == len(lanes):
            return {}
        if missing and not hold_missing:
            raise GesturecastError("step needs every stream's next frame: check ready() or pass hold_missing")
        started = time.perf_counter()
        self._advance_styles([row for row, lane in enumerate(lanes) if lane.pending])
        feats = np.stack([lane.pending[0][1] if lane.pending else self._silence() for lane in lanes])
        before = self._state.clone() if missing else None
        y, _ = self.backend.step(feats, self._state)
        if missing:
            hold_rows(self._state, before, missing, self._dims)
        rows = [row for row, lane in enumerate(lanes) if lane.pending]
        frames = [lanes[row].pending.popleft() for row in rows]
        outputs = y if len(rows) == len(lanes) else y[rows]  # indexing by a list copies: only when some are held
        decoded = decode_streams(
            [lanes[row].generator for row in rows],
            [index for index, _, _ in frames],
            outputs,
            [level for _, _, level in frames],
        )
        names = list(self._lanes)
        poses = {names[row]: pose for row, pose in zip(rows, decoded)}
        self.step_seconds.append(time.perf_counter() - started)
        return poses

    def step_ready(self, most: int = BLOCK_MAX) -> list[dict[str, Pose]]:
        """Every frame that all streams have audio for (at most `most`), stepped one by one and decoded together
        (`decode_frames`): the Poses of each frame in order, as that many calls of `step` give them. A non-finite
        pose's restart (`restart`) then comes after the block, whose later frames of that stream are held too."""
        lanes = list(self._lanes.values())
        count = min([len(lane.pending) for lane in lanes] + [most])
        if count == 0:
            return []
        started = time.perf_counter()
        outputs, frames = [], []
        for _ in range(count):
            self._advance_styles(range(len(lanes)))
            frame = [lane.pending.popleft() for lane in lanes]
            outputs.append(self.backend.step(np.stack([feats for _, feats, _ in frame]), self._state)[0])
            frames.append(frame)
        decoded = decode_frames(
            [lane.generator for lane in lanes],
            [[index for index, _, _ in frame] for frame in frames],
            np.stack(outputs),
            [[level for _, _, level in frame] for frame in frames],
        )
        names = list(self._lanes)
        self.step_seconds.extend([(time.perf_counter() - started) / count] * count)
        return [dict(zip(names, poses)) for poses in decoded]

    def _advance_styles(self, rows: Sequence[int]) -> None:
        """One frame of style crossfade and choice latent for the lanes at `rows` (those about to step), and the
        network's FiLM recomputed for the batch when any of their conditions changed."""
        lanes = list(self._lanes.values())
        restyle = False
        for row in rows:
            embedding = lanes[row].generator.advance_style()
            if embedding is not None:
                self._embeddings[row] = embedding
                restyle = True
        if restyle:
            self.backend.restyle(self._state, self._embeddings)

    def _batch_dims(self) -> Any:
        """The batch dimension of every state tensor (found once, when a second stream joins)."""
        if self._dims is None:
            y0, probe = self.model.initial_pose(), np.zeros(self._embeddings.shape[1], np.float32)
            one, two = self.backend.init_state(1, probe, y0), self.backend.init_state(2, probe, y0)
            if not isinstance(one, StreamState):
                raise GesturecastError("batched streams need the numpy or torch backend, not onnx")
            self._dims = batch_dims(one, two)
        return self._dims

    def _silence(self) -> np.ndarray:
        """A placeholder feature row for a held stream (its result is discarded)."""
        return np.zeros(self.model.numpy_model.in_dim, np.float32)

    def _lane(self, name: str) -> _Lane:
        """The lane of `name`, or a GesturecastError naming the running streams."""
        lane = self._lanes.get(name)
        if lane is None:
            raise GesturecastError(f"no stream named {name!r} (running: {', '.join(self._lanes) or 'none'})")
        return lane
