"""The streaming generator: 16 kHz audio in, one decoded pose per 30 fps frame out.

It keeps the streaming contract of docs/design.md ("Streaming contract"). Per frame: causal speech
features -> normalise -> GestureModel.step (batch 1, FiLM cached) -> denormalise ->
local joint transforms + incrementally integrated root -> root mode -> FK. The math is the offline path's
(`gesturecast.model.inference.generate.generate_features` + `features_to_motion`, whose streaming twins are in
model/features/motion_decoding.py), so a WAV streamed in chunks of any size gives the offline poses; state is
fixed-size (nothing grows per frame). The step backends are model/inference/backends.py's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.core.threads import set_threads
from gesturecast.model.features.arm_drift import ArmDrift
from gesturecast.model.features.motion_decoding import RootIntegrator, local_rotation_matrices, pose_transforms
from gesturecast.model.features.motion_features import axis_vector
from gesturecast.model.features.pause_hold import PauseHold
from gesturecast.model.features.silence import SILENCE_DBFS, audio_levels
from gesturecast.model.features.speech_features import (
    SpeechFeatureConfig,
    StreamingSpeechFeatures,
    pose_frame_index_scalar,
    push_many,
    split_rows,
)
from gesturecast.model.features.wrist_lag import WristLag
from gesturecast.model.geometry.rotations import quat_from_matrix, quat_identity
from gesturecast.model.geometry.units import metres_per_unit
from gesturecast.model.inference.backends import StepBackend, make_step_backend
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.nets.choice_noise import prior_latent
from gesturecast.stream.live.energy import EnergyRamp, EnergyScaler
from gesturecast.stream.live.listening import ListeningLayer
from gesturecast.stream.live.root_modes import ANCHOR_RADIUS_M as ANCHOR_RADIUS_M
from gesturecast.stream.live.root_modes import ROOT_MODES as ROOT_MODES
from gesturecast.stream.live.root_modes import RootMode
from gesturecast.stream.live.root_modes import anchor_step as anchor_step


@dataclass(frozen=True)
class Pose:
    """One generated frame. Arrays are read-only (held poses share them). Positions in skeleton units,
    quaternions w, x, y, z; local transforms are BVH-style (the skeleton's roots placed in the world)."""

    index: int
    time: float  # s of the audio that produced it: index / fps
    features: np.ndarray  # (D,) raw (denormalised) pose features
    local_rotations: np.ndarray  # (J, 4) relative to the parent joint
    local_positions: np.ndarray  # (J, 3)
    root_rotation: np.ndarray  # (4,) the root frame after the root mode
    root_position: np.ndarray  # (3,)
    world_matrices: np.ndarray  # (J, 3, 3) world rotations as matrices (FK's own form)
    world_positions: np.ndarray  # (J, 3)
    base_rotation: np.ndarray  # (4,) joint 0 relative to the root frame, before the root is applied
    base_position: np.ndarray  # (3,) (what VMC's Hips bone carries: its Root/Pos carries the root)
    audio_level: float  # RMS dBFS of the 50 ms of input audio that ends where this frame's audio ends
    style: str

    @property
    def world_rotations(self) -> np.ndarray:
        """World rotations (J, 4), converted on demand (the publishers do not need them)."""
        return quat_from_matrix(self.world_matrices)


def decode_streams(
    generators: Sequence[StreamingGenerator], indices: Sequence[int], outputs: np.ndarray, levels: Sequence[float]
) -> list[Pose]:
    """The Poses of one frame of several streams of one model from their normalised outputs (B, D),
    decoded in one batch (`StreamingGenerator.decode` for each, in one go); paused streams hold."""
    return decode_frames(generators, [indices], np.asarray(outputs)[None], [levels])[0]


def decode_frames(
    generators: Sequence[StreamingGenerator],
    indices: Sequence[Sequence[int]],
    outputs: np.ndarray,
    levels: Sequence[Sequence[float]],
) -> list[list[Pose]]:
    """`decode_streams` of T consecutive frames (outputs (T, B, D), indices and levels T × B): each frame's layers
    and root step in frame order, then the joint transforms of all of them in one batch (a block of frames stepped
    together pays for them once, not T times); the same Poses, bit for bit, as T calls of `decode_streams`."""
    model = generators[0].model
    features = model.motion_norm.invert(np.asarray(outputs, dtype=np.float64))
    decoded_rows: dict[tuple[int, int], int] = {}  # (frame, stream) -> row of the joint transforms' batch
    roots: list[tuple[np.ndarray, np.ndarray]] = []
    locals_: list[np.ndarray] = []
    for t in range(features.shape[0]):
        active = []
        for k, generator in enumerate(generators):
            generator.track_listening(levels[t][k])
            if not generator.paused:
                active.append(k)
        if not active:
            continue
        streams = [generators[k] for k in active]
        rows = features[t] if len(active) == len(generators) else features[t, active]  # a view, or a copy put back
        for row, generator, k in zip(rows, streams, active):
            generator.apply_listening(row)
            generator.apply_energy(row)
            generator.apply_hold(row, levels[t][k])
        # the drift (times each stream's energy) and the wrists' follow-through, all streams in one batch each; the
        # local rotation matrices, made once here, serve the wrists and the joint transforms below
        scales = [g._energy.value for g in streams]
        ArmDrift.apply_many([g._drift for g in streams], rows, [levels[t][k] for k in active], scales)
        local = local_rotation_matrices(rows, model.layout)
        WristLag.apply_many([g._wrists for g in streams], rows, local)
        locals_.append(local)
        if len(active) != len(generators):
            features[t, active] = rows
        rotations, positions = RootIntegrator.step_streams([g._root for g in streams], rows)
        for row, generator in enumerate(streams):
            rotations[row], positions[row] = generator.apply_root_mode(rotations[row], positions[row])
        roots.append((rotations, positions))
        decoded_rows |= {(t, k): len(decoded_rows) + n for n, k in enumerate(active)}
    if decoded_rows:
        frame_of, stream_of = zip(*decoded_rows)
        decoded = features[list(frame_of), list(stream_of)]
        root_rotations, root_positions = (np.concatenate(parts) for parts in zip(*roots))
        local = locals_[0] if len(locals_) == 1 else np.concatenate(locals_)
        transforms = pose_transforms(decoded, model.layout, model.skeleton, root_rotations, root_positions, local)
        _read_only(decoded, root_rotations, root_positions, *transforms)  # and so every row view handed out
    poses: list[list[Pose]] = []
    for t in range(features.shape[0]):  # in frame order, so a held pose is the last one decoded before it
        frame = []
        for k, generator in enumerate(generators):
            row = decoded_rows.get((t, k))
            if row is None:
                frame.append(generator.held_pose(indices[t][k], levels[t][k]))
                continue
            parts = (part[row] for part in transforms)
            frame.append(
                generator.finish_pose(
                    indices[t][k], decoded[row], root_rotations[row], root_positions[row], *parts, levels[t][k]
                )
            )
        poses.append(frame)
    return poses


def listen_many(
    generators: Sequence[StreamingGenerator], chunks: Sequence[np.ndarray]
) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """`StreamingGenerator.listen` of one chunk for each of several streams of one model, with one FFT and one
    normalisation for all of them (the per-stream audio work of many avatars in one process)."""
    if not generators:
        return []
    if any(g.model is not generators[0].model for g in generators):
        raise GesturecastError("listen_many needs streams of one model")
    mono = []
    for samples in chunks:
        chunk = np.asarray(samples, dtype=np.float64)
        if chunk.ndim > 1 and sorted(chunk.shape)[-2] > 1:
            raise GesturecastError(f"audio must be mono, got an array of shape {chunk.shape}")
        mono.append(chunk.reshape(-1))
    firsts = [g._speech.frames_emitted for g in generators]
    frames = push_many([g._speech for g in generators], mono)
    counts = [f.shape[0] for f in frames]
    levels = [g._levels(chunk, first, n) for g, chunk, first, n in zip(generators, mono, firsts, counts)]
    joined = frames[0] if len(frames) == 1 else np.concatenate(frames)
    feats = split_rows(generators[0].model.audio_features(joined), counts)
    return list(zip(firsts, feats, levels))


def _read_only(*arrays: np.ndarray) -> None:
    """Freeze arrays handed out inside Poses (views of a frozen array are frozen too)."""
    for array in arrays:
        array.setflags(write=False)


class StreamingGenerator:
    """One live stream of poses from audio with a style; `push` audio as it arrives, get poses back.

    The style starts at its mu, or at a sample (seeded, `temperature` > 0). `threads` sets numpy's BLAS threads (and
    torch's, once in use) for the process (one is best for latency: docs/design.md, "Performance").
    `backend` steps the networks (default: the numpy fp32 step; see `make_step_backend`). `energy` scales the
    joints' motion about the rest pose (energy.py; 1: as generated). `listening` adds seeded nods and a weight shift
    after a long silence (listening.py; False: the model's output as is). Deterministic for given inputs.
    """

    def __init__(
        self,
        model: PretrainedModel,
        style: str,
        *,
        seed: int = 0,
        temperature: float = 0.0,
        root_mode: str = "anchored",
        crossfade_frames: int = 15,
        threads: int = 1,
        backend: StepBackend | None = None,
        energy: float = 1.0,
        listening: bool = True,
    ) -> None:
        if root_mode not in ROOT_MODES:
            raise GesturecastError(f"unknown root mode {root_mode!r}: use one of {', '.join(ROOT_MODES)}")
        if crossfade_frames < 0:
            raise GesturecastError(f"crossfade frames must be >= 0, got {crossfade_frames}")
        if threads < 1:
            raise GesturecastError(f"threads must be >= 1, got {threads}")
        if temperature < 0:
            raise GesturecastError(f"temperature must be >= 0, got {temperature}")
        set_threads(threads)
        self.model = model
        self.backend: StepBackend = make_step_backend(model, threads=threads) if backend is None else backend
        self.root_mode = root_mode
        self.crossfade_frames = crossfade_frames
        self.fps = model.fps
        self._speech = StreamingSpeechFeatures(SpeechFeatureConfig(fps=int(model.fps)))
        self._root = RootIntegrator(model.layout, model.fps)
        radius = ANCHOR_RADIUS_M / metres_per_unit(model.skeleton.units)
        self._root_mode = RootMode(root_mode, model.fps, axis_vector(model.layout.up_axis), radius)
        self.anchor_radius = radius
        self._initial_style = style
        self._initial_embedding = model.style_embedding(style, seed=seed, temperature=temperature)
        self._choices = model.choice_schedule(seed)
        self._initial_prior = model.choice_prior(style, self._initial_embedding)
        self._initial_energy = energy
        self._energy = EnergyRamp(model.fps, energy)
        self._energy_scaler = EnergyScaler(
            model.layout, self._rest_features(), skeleton=model.skeleton, fps=model.fps, seed=seed
        )
        self._listening = ListeningLayer(model.layout, model.skeleton.names, model.fps, seed) if listening else None
        self._hold = PauseHold(model.layout, model.skeleton, model.fps)
        self._drift = ArmDrift(model.layout, model.skeleton, model.fps, seed)
        self._wrists = WristLag(model.layout, model.skeleton, model.fps)
        self.reset()

    def reset(self) -> None:
        """Restore the state right after construction: no audio heard, initial style, root at the origin, unpaused."""
        self._speech.reset()
        self._root.reset()
        if self._choices is not None:
            self._choices.reset()
        self._prior = self._prior_from = self._prior_to = self._initial_prior
        self._state = self.backend.init_state(1, self._condition(self._initial_embedding), self.model.initial_pose())
        self._embedding = self._initial_embedding.copy()
        self._fade_from = self._fade_to = self._embedding
        self._fade_pos = self._fade_len = 0
        self._style, self._blend = self._initial_style, ()
        self._label = self._style
        self._paused = False
        self._energy.reset(self._initial_energy)
        self._energy_scaler.reset()
        if self._listening is not None:
            self._listening.reset()
        self._hold.reset()
        self._drift.reset()
        self._wrists.reset()
        self._tail = np.zeros(self._speech.cfg.n_fft)
        self._received = 0
        self._root_mode.reset()
        self._last = self._rest_pose()

    def restart_motion(self, last: Pose | None) -> None:
        """After a non-finite pose: the network state and root afresh (audio and frame count go on), the style
        back to the initial one if the current embedding is not finite, and `last` (or the rest pose) held."""
        self._root.reset()
        self._root_mode.reset()
        self._hold.reset()
        self._wrists.reset()
        if not (np.isfinite(self._embedding).all() and np.isfinite(self._fade_to).all()):
            self._embedding = self._initial_embedding.copy()
            self._fade_from = self._fade_to = self._embedding
            self._prior = self._prior_from = self._prior_to = self._initial_prior
            self._fade_pos = self._fade_len = 0
            self._style, self._blend, self._label = self._initial_style, (), self._initial_style
        self._state = self.backend.init_state(1, self.current_condition, self.model.initial_pose())
        self._last = last if last is not None else self._rest_pose()

    @property
    def current_embedding(self) -> np.ndarray:
        """The style embedding (64,) the generator's FiLM was last computed from (a copy)."""
        return self._embedding.copy()

    @property
    def current_condition(self) -> np.ndarray:
        """What the generator's FiLM was last computed from: the style embedding followed by this frame's choice
        latent when the model has one (a new array)."""
        return self._condition(self._embedding)

    def _condition(self, embedding: np.ndarray) -> np.ndarray:
        """`embedding` with the current choice latent appended (its seeded noise through the style's prior,
        model/nets/choices.py), or a copy of it alone."""
        if self._choices is None:
            return embedding.copy()
        return np.concatenate([embedding, prior_latent(*self._prior, self._choices.noise)])

    @property
    def paused(self) -> bool:
        """Whether the pose is held (see `set_paused`)."""
        return self._paused

    def set_style(self, name_or_bvh: str, blend: Sequence[tuple[str, float]] = (), frames: int | None = None) -> None:
        """Crossfade to a named style or a BVH exemplar (its mu), optionally blended with other styles,
        linearly over `frames` frames (default `crossfade_frames`; 0 switches at the next frame)."""
        target = self.model.style_embedding(name_or_bvh, list(blend))
        prior = self.model.choice_prior(name_or_bvh, target, blend)
        self._style, self._blend, self._label = name_or_bvh, tuple(blend), name_or_bvh
        self._fade(target, prior, frames)

    def vary(self, seed: int, temperature: float = 1.0) -> None:
        """Crossfade to a new sample of the current style (mu + temperature * sigma * eps, seeded)."""
        target = self.model.style_embedding(self._style, list(self._blend), seed=seed, temperature=temperature)
        self._fade(target, self.model.choice_prior(self._style, target, self._blend), None)

    def set_paused(self, paused: bool) -> None:
        """Hold the pose (audio is still consumed and the model still steps, so time runs on and the
        speech context stays current); unpausing resumes from the model's current motion."""
        self._paused = bool(paused)

    @property
    def energy(self) -> float:
        """The energy asked for (the value a ramp under way is heading to): see `set_energy`."""
        return self._energy.target

    def set_energy(self, energy: float) -> None:
        """Ramp the motion's energy to `energy` in [0, MAX_ENERGY] over energy.RAMP_S: 0 holds the joints at the rest
        pose, 1 is the motion as generated, above 1 larger (GesturecastError outside the range)."""
        self._energy.set(energy)

    def apply_energy(self, features: np.ndarray) -> None:
        """One frame of the energy ramp on this frame's raw pose features (D,), in place, before they are decoded."""
        self._energy_scaler.apply(features, self._energy.step())

    def apply_hold(self, features: np.ndarray, level: float) -> None:
        """This frame's hold of the arms in pauses (model/features/pause_hold.py) on its raw pose features (D,), from
        its audio level, in place, after energy and before the wrists: what offline generation applies too."""
        self._hold.apply(features, level)

    @property
    def hold_weight(self) -> float:
        """How much the last frame held the arms, 0 (the model's motion) to 1 (held in a pause)."""
        return self._hold.weight

    @property
    def listening(self) -> bool:
        """Whether the stream is in the listening state (a long silence: listening.py) at its last frame."""
        return self._listening is not None and self._listening.listening

    @property
    def listening_weight(self) -> float:
        """How much of the listening motion the last frame got, 0 to 1 (0 when listening is off)."""
        return 0.0 if self._listening is None else self._listening.weight

    def track_listening(self, level: float) -> None:
        """One frame of the listening state from this frame's audio level, paused or not (silence counts while held)."""
        if self._listening is not None:
            self._listening.step(level)

    def apply_listening(self, features: np.ndarray) -> None:
        """This frame's listening motion on its raw pose features (D,), in place, before energy and decoding."""
        if self._listening is not None:
            self._listening.apply(features)

    def push(self, samples: np.ndarray) -> list[Pose]:
        """Feed 16 kHz mono float samples (any length); returns the poses that became complete (stepped one by one,
        decoded together: `decode_frames`)."""
        first, feats, levels = self.listen(samples)
        outputs = []
        for offset in range(feats.shape[0]):
            embedding = self.advance_style()
            if embedding is not None:
                self.backend.restyle(self._state, embedding)
            outputs.append(self.backend.step(feats[offset : offset + 1], self._state)[0])
        if not outputs:
            return []
        indices = [[first + offset] for offset in range(len(outputs))]
        return [frame[0] for frame in decode_frames([self], indices, np.stack(outputs), levels[:, None].tolist())]

    def listen(self, samples: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
        """The audio half of `push` (no network step): samples -> (index of the first new frame, its
        normalised audio features (n, 81), the frames' audio levels (n,)). A batched caller steps them."""
        return listen_many([self], [samples])[0]

    def _levels(self, chunk: np.ndarray, first: int, count: int) -> np.ndarray:
        """Audio levels of the `count` frames from `first` that `chunk` completed; then keeps its tail."""
        cfg, offset = self._speech.cfg, self._received - self._tail.shape[0]
        ends = [pose_frame_index_scalar(k, cfg)[1] * cfg.hop - offset for k in range(first, first + count)]
        levels = audio_levels(self._tail, chunk, ends) if count else np.zeros(0)
        self._advance_tail(chunk)
        return levels

    def _advance_tail(self, chunk: np.ndarray) -> None:
        """Keep the last n_fft raw input samples for the audio level."""
        window = self._tail.shape[0]
        if chunk.shape[0] >= window:
            self._tail[:] = chunk[-window:]
        elif chunk.shape[0] > 0:
            self._tail[: -chunk.shape[0]] = self._tail[chunk.shape[0] :]
            self._tail[-chunk.shape[0] :] = chunk
        self._received += chunk.shape[0]

    def _fade(self, target: np.ndarray, prior: tuple[np.ndarray, np.ndarray], frames: int | None) -> None:
        """Start a linear crossfade from the current embedding and choice prior to `target` and `prior`."""
        frames = self.crossfade_frames if frames is None else frames
        if frames < 0:
            raise GesturecastError(f"crossfade frames must be >= 0, got {frames}")
        self._fade_from, self._fade_to = self._embedding, target
        self._prior_from, self._prior_to = self._prior, prior
        self._fade_pos, self._fade_len = 0, max(frames, 1)

    def advance_style(self) -> np.ndarray | None:
        """One crossfade step of the style and one frame of the choice latent, before each frame's network step:
        the condition to restyle the network with (`current_condition`), or None when neither changed (then the
        cached FiLM is used as is)."""
        chose = self._choices is not None and self._choices.advance()
        if self._fade_pos >= self._fade_len:
            return self.current_condition if chose else None
        self._fade_pos += 1
        if self._fade_pos == self._fade_len:
            self._embedding, self._prior = self._fade_to, self._prior_to
        else:
            weight = self._fade_pos / self._fade_len
            self._embedding = (1.0 - weight) * self._fade_from + weight * self._fade_to  # stays float32
            (mean_from, scale_from), (mean_to, scale_to) = self._prior_from, self._prior_to
            self._prior = (1.0 - weight) * mean_from + weight * mean_to, (1.0 - weight) * scale_from + weight * scale_to
        return self.current_condition

    def apply_root_mode(self, rotation: np.ndarray, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The root this stream sends, from its integrated (free) root of this frame: free as is, anchored
        pulled back towards the origin and the start heading, locked at identity and the origin (root_modes.py)."""
        return self._root_mode.apply(rotation, position)

    def finish_pose(
        self,
        index: int,
        features: np.ndarray,
        root_rotation: np.ndarray,
        root_position: np.ndarray,
        rotations: np.ndarray,
        positions: np.ndarray,
        world_matrices: np.ndarray,
        world_positions: np.ndarray,
        base_rotation: np.ndarray,
        base_position: np.ndarray,
        level: float,
    ) -> Pose:
        """Wrap one frame's decoded arrays (see `pose_transforms`; read-only views of its batch) in a Pose and
        remember it as the last."""
        self._last = Pose(
            index,
            index / self.fps,
            features,
            rotations,
            positions,
            root_rotation,
            root_position,
            world_matrices,
            world_positions,
            base_rotation,
            base_position,
            level,
            self._label,
        )
        return self._last

    def held_pose(self, index: int, level: float) -> Pose:
        """The last pose again, stamped as frame `index` (what a paused stream sends)."""
        return replace(self._last, index=index, time=index / self.fps, audio_level=level, style=self._label)

    def _rest_pose(self) -> Pose:
        """What a stream paused before its first frame holds: the initial (rest) pose at the origin."""
        features = self._rest_features()
        rotation, position = quat_identity((1,)), np.zeros((1, 3))
        transforms = pose_transforms(features[None], self.model.layout, self.model.skeleton, rotation, position)
        _read_only(features, rotation, position, *transforms)
        return self.finish_pose(-1, features, rotation[0], position[0], *(t[0] for t in transforms), SILENCE_DBFS)

    def _rest_features(self) -> np.ndarray:
        """The model's rest pose as raw (denormalised) pose features (D,), a new array."""
        return self.model.motion_norm.invert(self.model.initial_pose().astype(np.float64))

    def decode(self, index: int, y: np.ndarray, level: float) -> Pose:
        """The Pose of frame `index` from the model's normalised output y (D,) (advancing the root), or
        the held pose when paused. Called once per frame, in order, by whoever stepped the network."""
        return decode_streams([self], [index], y[None], [level])[0]
