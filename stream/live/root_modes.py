"""Root modes: the root a stream sends, from the root integrated from the model's predicted velocities.

- `free`: the integrated root as it is (the body may walk off and turn on the spot).
- `anchored`: the root's own motion, frame by frame, with its translation and its heading (the yaw about the up
  axis) each pulled back towards the start by a leaky integrator: translation with ANCHOR_TAU_S and clipped to
  ANCHOR_RADIUS_M, heading with HEADING_TAU_S and never pulled by more than MAX_HEADING_STEP_DEG in one frame, so
  slow drift never builds up while short turns, sways and the root's tilt pass as generated. The body steps in the
  direction it is sent facing (each frame's displacement is turned with the heading's correction).
- `locked`: the start's root, identity at the origin, every frame (the body keeps its pose relative to the root).

Per stream the state is a few numbers of fixed size (`RootMode`); nothing grows with the stream's length.
"""

from __future__ import annotations

import math

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.geometry.rotations import quat_identity

ROOT_MODES = ("free", "anchored", "locked")
#: Time constant (s) with which "anchored" pulls the root's translation back to the origin.
ANCHOR_TAU_S = 2.0
#: Farthest "anchored" lets the root get from the origin, in metres (converted to skeleton units).
ANCHOR_RADIUS_M = 0.5
#: Time constant (s) with which "anchored" pulls the root's heading back to the start heading.
HEADING_TAU_S = 4.0
#: Most "anchored" turns the heading back in one frame, in degrees (a slow, smooth return, never a snap).
MAX_HEADING_STEP_DEG = 0.25


def anchor_step(offset: np.ndarray, delta: np.ndarray, decay: float, radius: float) -> np.ndarray:
    """Anchored root (3,): add the free root's displacement (3,) this frame, shrink towards the origin by `decay`,
    and clip to `radius` (so the avatar wanders a little, smoothly, but never far)."""
    moved = [(o + d) * decay for o, d in zip(offset.tolist(), delta.tolist())]
    norm = math.sqrt(sum(m * m for m in moved))
    return np.array([m * (radius / norm) for m in moved] if norm > radius else moved)


def wrap_angle(angle: float) -> float:
    """An angle in radians mapped to [-pi, pi), so a heading returns the shorter way round."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def heading_step(heading: float, turn: float, decay: float, max_step: float) -> float:
    """Anchored heading (radians from the start): add the free root's turn this frame, shrink towards 0 by
    `decay` but by at most `max_step`, so a drift is held and the pull back is bounded and smooth."""
    moved = wrap_angle(heading + turn)
    pull = min(max(moved * (1.0 - decay), -max_step), max_step)
    return moved - pull


def yaw_about(rotation: np.ndarray, up: np.ndarray) -> float:
    """The twist (radians) of a unit quaternion (4,) about the unit axis `up`: its heading, tilt set aside."""
    w, x, y, z = rotation.tolist()
    ux, uy, uz = up.tolist()
    return 2.0 * math.atan2(x * ux + y * uy + z * uz, w)


def turn_rotation(rotation: np.ndarray, up: np.ndarray, angle: float) -> np.ndarray:
    """The unit quaternion (4,) `rotation` followed by a turn of `angle` radians about the world axis `up`."""
    w, x, y, z = rotation.tolist()
    c, s = math.cos(0.5 * angle), math.sin(0.5 * angle)
    ux, uy, uz = up.tolist()
    ux, uy, uz = s * ux, s * uy, s * uz
    return np.array(
        [
            c * w - ux * x - uy * y - uz * z,
            c * x + ux * w + uy * z - uz * y,
            c * y - ux * z + uy * w + uz * x,
            c * z + ux * y - uy * x + uz * w,
        ]
    )


def turn_vector(vector: np.ndarray, up: np.ndarray, angle: float) -> np.ndarray:
    """The vector (3,) turned by `angle` radians about the unit axis `up` (Rodrigues' formula)."""
    x, y, z = vector.tolist()
    ux, uy, uz = up.tolist()
    c, s = math.cos(angle), math.sin(angle)
    along = (ux * x + uy * y + uz * z) * (1.0 - c)
    return np.array(
        [
            c * x + s * (uy * z - uz * y) + along * ux,
            c * y + s * (uz * x - ux * z) + along * uy,
            c * z + s * (ux * y - uy * x) + along * uz,
        ]
    )


class RootMode:
    """One stream's root mode and its state: `apply` each frame's integrated root, in order, to get the root sent."""

    mode: str
    up: np.ndarray  # (3,) unit up axis of the skeleton, the axis the heading turns about
    radius: float  # skeleton units: the farthest "anchored" lets the root get from the origin
    decay: float  # per-frame shrink of the anchored translation
    heading_decay: float  # per-frame shrink of the anchored heading
    max_heading_step: float  # radians: the most the anchored heading is pulled back in one frame
    offset: np.ndarray  # (3,) the anchored root's position
    heading: float  # radians: the anchored root's heading relative to the start
    _free_position: np.ndarray  # (3,) the integrated root's position at the last frame
    _free_yaw: float  # radians: the integrated root's heading at the last frame

    def __init__(self, mode: str, fps: float, up: np.ndarray, radius: float) -> None:
        if mode not in ROOT_MODES:
            raise GesturecastError(f"unknown root mode {mode!r}: use one of {', '.join(ROOT_MODES)}")
        self.mode = mode
        self.up = np.asarray(up, dtype=np.float64) / float(np.linalg.norm(up))
        self.radius = float(radius)
        self.decay = math.exp(-1.0 / (fps * ANCHOR_TAU_S))
        self.heading_decay = math.exp(-1.0 / (fps * HEADING_TAU_S))
        self.max_heading_step = math.radians(MAX_HEADING_STEP_DEG)
        self.reset()

    def reset(self) -> None:
        """Back to before the first frame: the integrated and the sent root at identity and the origin."""
        self._free_position = np.zeros(3)
        self._free_yaw = 0.0
        self.offset = np.zeros(3)
        self.heading = 0.0

    def apply(self, rotation: np.ndarray, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The root to send (rotation (4,), position (3,)) for this frame's integrated root: free as is (the
        rotation is `rotation` itself), anchored pulled back towards the start, locked at identity and the origin."""
        if self.mode == "free":
            return rotation, position.copy()
        if self.mode == "locked":
            return quat_identity(()), np.zeros(3)
        yaw = yaw_about(rotation, self.up)
        turn = wrap_angle(yaw - self._free_yaw)
        delta = position - self._free_position
        self._free_yaw = yaw
        self._free_position[:] = position
        self.heading = heading_step(self.heading, turn, self.heading_decay, self.max_heading_step)
        correction = wrap_angle(self.heading - yaw)
        self.offset = anchor_step(self.offset, turn_vector(delta, self.up, correction), self.decay, self.radius)
        return turn_rotation(rotation, self.up, correction), self.offset.copy()
