"""Procedural fingers: the 30 VRM humanoid finger bones of both hands, from the arm motion, per frame.

The shipped model's skeleton has no finger joints, so each frame the hands are posed from the world positions of
the wrists, elbows, shoulders and hips: a relaxed curl at rest (deeper from index to little, the thumb slightly in);
an open, slightly spread palm when a hand is raised above the hip–shoulder midpoint and held in front of or beside
the body (presenting); a looser, slightly deeper curl while a hand moves fast (beats); and, when an arm is held
stretched far out, sometimes a pointing hand (index extended, the other fingers curled, the thumb over them),
chosen per hold by a seeded draw. The joint angles follow their target through a first-order low-pass of time
constant SMOOTH_S, so the fingers never snap. The work per frame is a few fixed-size numpy operations.

Convention (VRM humanoid normalized T-pose, right-handed like the rest of the Frame: +X the character's left, +Y up,
+Z forward; identity is the T-pose with the palms facing down): the left fingers point along +X and the right along
-X. Flexion bends a finger towards the palm (-Y): about -Z for the left hand and +Z for the right. Spread turns
a finger within the palm's plane towards the thumb side (+Z; the thumb away from the index): about -Y (left)
and +Y (right). The thumb lies
between +X and +Z (left) and flexes across and under the palm about (1/2, √2/2, -1/2) on the left. Every right
axis is the left one mirrored through the X = 0 plane, (x, y, z) -> (x, -y, -z), so a right-hand rotation is its
left twin with y and z negated. The wire converts these to Unity's axes like every other bone.

The hand (wrist) bone is not touched here, so every output agrees on it: the model generates its rotation, with
the follow-through of model/features/wrist_lag.py applied to the pose itself, before any output.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from gesturecast.model.geometry.retarget import Retargeter
from gesturecast.stream.wire.ws_protocol import FINGER_REST_OFFSETS as FINGER_REST_OFFSETS  # the positions VMC sends

#: Time constant (s) of the low-pass that takes the finger angles to their target.
SMOOTH_S = 0.15
#: Presenting: wrist height above the hip–shoulder midpoint (m) where the open palm starts and is full ...
RAISE_M = (0.10, 0.25)
#: ... times how far the wrist is in front of the shoulders (m) or out beyond its shoulder (m).
FORWARD_M = (0.33, 0.39)
SIDEWAYS_M = (0.20, 0.35)
#: Beats: wrist speed (m/s) where the looser curl starts and is full.
BEAT_SPEED = (0.5, 1.5)
#: Pointing: a straight arm (shoulder to wrist over the arm's length), the wrist above the hip–shoulder midpoint,
#: held below HOLD_SPEED m/s for HOLD_S ...
REACH = 0.84
HOLD_SPEED = 0.35
HOLD_S = 0.3
#: ... points with this chance per hold; the hold ends when the reach drops under REACH - REACH_SLACK or it moves.
POINT_CHANCE = 0.5
REACH_SLACK = 0.03
#: The bones whose world positions are read (humanoid names; the source joint is looked up once).
BODY_BONES = ("Hips", "LeftUpperArm", "RightUpperArm", "LeftLowerArm", "RightLowerArm", "LeftHand", "RightHand")

# Hand shapes in degrees, per finger (FINGERS order): proximal, intermediate, distal flexion, then the spread.
REST = np.array([[15, 10, 8, 0], [12, 18, 12, 3], [18, 24, 15, 0], [24, 30, 18, -3], [30, 35, 20, -6]], float)
OPEN = np.array([[-5, 0, 0, 12], [-3, 3, 2, 8], [-3, 3, 2, 0], [-3, 3, 2, -7], [-3, 3, 2, -14]], float)
BEAT = np.array([[22, 16, 10, 0], [24, 30, 18, 1], [30, 36, 21, 0], [36, 42, 24, -1], [42, 46, 26, -2]], float)
POINT = np.array([[35, 30, 20, -5], [0, 0, 0, 2], [65, 85, 45, 0], [70, 90, 50, -2], [75, 90, 55, -4]], float)

_ROOT_HALF = math.sqrt(0.5)
# Left-hand axes per finger: flexion, spread (the right hand's are mirrored: y and z negated).
_LEFT_FLEX = np.array([[0.5, _ROOT_HALF, -0.5]] + [[0.0, 0.0, -1.0]] * 4)
_LEFT_SPREAD = np.array([[0.0, -1.0, 0.0]] * 5)
_MIRROR = np.array([1.0, -1.0, -1.0])
_LEFT_AXES = np.concatenate([np.repeat(_LEFT_FLEX[:, None], 3, axis=1), _LEFT_SPREAD[:, None]], axis=1)
_AXES = np.stack([_LEFT_AXES, _LEFT_AXES * _MIRROR])  # (2, 5, 4, 3): per hand and finger, as the angles
_NEXT, _AFTER = np.array([1, 2, 0]), np.array([2, 0, 1])


def _hamilton_table() -> np.ndarray:
    """(16, 4): the Hamilton product a b as one product, (a_j b_k flattened over j, k) @ table (w, x, y, z order)."""
    table = np.zeros((4, 4, 4))
    for out, terms in enumerate(
        (
            ((0, 0, 1), (1, 1, -1), (2, 2, -1), (3, 3, -1)),
            ((0, 1, 1), (1, 0, 1), (2, 3, 1), (3, 2, -1)),
            ((0, 2, 1), (1, 3, -1), (2, 0, 1), (3, 1, 1)),
            ((0, 3, 1), (1, 2, 1), (2, 1, -1), (3, 0, 1)),
        )
    ):
        for j, k, sign in terms:
            table[j, k, out] = sign
    return table.reshape(16, 4)


_HAMILTON = _hamilton_table()
_SIDE = np.array([1.0, -1.0])  # the left hand's outward is +lateral, the right's -lateral


def _ramp(values: np.ndarray, span: tuple[float, float]) -> np.ndarray:
    """0 below span[0], 1 above span[1], linear between."""
    return np.minimum(np.maximum((values - span[0]) / (span[1] - span[0]), 0.0), 1.0)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The cross product of two 3-vectors (np.cross costs ten times more for one pair)."""
    return a[_NEXT] * b[_AFTER] - a[_AFTER] * b[_NEXT]


def _lengths(vectors: np.ndarray) -> np.ndarray:
    """The lengths of the rows of (n, 3) (np.linalg.norm's argument handling costs more than this on two rows)."""
    return np.sqrt(np.add.reduce(vectors * vectors, axis=1))


def shape_rotations(angles: np.ndarray) -> np.ndarray:
    """The (30, 4) local rotations (w, x, y, z) of FINGER_BONES for hand angles (2, 5, 4) in degrees (left, right;
    per finger the three flexions and the spread, as REST); the spread turns the proximal bone after its flexion."""
    half = np.radians(angles) * 0.5
    rotations = np.empty((2, 5, 4, 4))  # three flexions, then the spread; the axes are unit vectors already
    rotations[..., 0] = np.cos(half)
    np.multiply(_AXES, np.sin(half)[..., None], out=rotations[..., 1:])
    spread, flexion = rotations[:, :, 3], rotations[:, :, 0]  # the proximal bone: the spread after its flexion
    rotations[:, :, 0] = (spread[..., :, None] * flexion[..., None, :]).reshape(2, 5, 16) @ _HAMILTON
    return rotations[:, :, :3].reshape(-1, 4)


def hand_joints(retargeter: Retargeter) -> dict[str, int]:
    """The source joint whose world position is each of BODY_BONES' start (the first joint of its chain)."""
    missing = [bone for bone in BODY_BONES if bone not in retargeter.bone_names]
    if missing:
        raise ValueError(f"the skeleton map has no {', '.join(missing)}: procedural fingers need the arms and hips")
    return {bone: retargeter.chains[retargeter.bone_names.index(bone)][0] for bone in BODY_BONES}


class LiveHands:
    """Both hands' fingers of one stream: `fill` frame by frame from the world positions (metres) of the source
    joints; deterministic for a seed."""

    def __init__(self, joints: Mapping[str, int], fps: float, seed: int = 0) -> None:
        """`joints`: the source joint index of each of BODY_BONES (see `hand_joints`)."""
        self._index = np.array([joints[bone] for bone in BODY_BONES], dtype=np.intp)
        self._dt = 1.0 / fps
        self._alpha = 1.0 - math.exp(-self._dt / SMOOTH_S)
        self._hold_frames = max(int(round(HOLD_S * fps)), 1)
        self._seed = seed
        self._angles = np.zeros((2, 5, 4))
        self._target = np.zeros((2, 5, 4))
        self._wrists = np.zeros((2, 3))
        self.reset()

    @classmethod
    def for_retargeter(cls, retargeter: Retargeter, fps: float, seed: int = 0) -> LiveHands:
        """The hands of a stream whose humanoid bones `retargeter` makes."""
        return cls(hand_joints(retargeter), fps, seed)

    def reset(self) -> None:
        """Fingers at rest, no hold under way, the seeded draws from their start."""
        self._angles[:] = REST
        self._rng = np.random.default_rng(self._seed)
        self._first = True
        self._held = [0, 0]
        self.pointing = [False, False]
        self.weights = np.zeros((2, 2))  # per hand: presenting, beat (of the last frame)

    @property
    def angles(self) -> np.ndarray:
        """The current hand angles (2, 5, 4) in degrees (a copy): see `shape_rotations`."""
        return self._angles.copy()

    def fill(self, world_positions: np.ndarray, out: np.ndarray) -> None:
        """Advance one frame from the source joints' world positions (J, 3) in metres and write the (30, 4)
        FINGER_BONES rotations into `out`."""
        points = world_positions[self._index]
        if not np.isfinite(points).all():  # a non-finite pose (the engine holds the last good one): no step
            out[:] = shape_rotations(self._angles)
            return
        hips, shoulders, elbows, wrists = points[0], points[1:3], points[3:5], points[5:7]
        middle = 0.5 * (shoulders[0] + shoulders[1])
        up, lateral = middle - hips, shoulders[0] - shoulders[1]
        up /= max(math.sqrt(up @ up), 1e-9)
        lateral -= (lateral @ up) * up
        lateral /= max(math.sqrt(lateral @ lateral), 1e-9)
        forward = _cross(lateral, up)
        speeds = np.zeros(2) if self._first else _lengths(wrists - self._wrists) / self._dt
        self._first = False
        self._wrists[:] = wrists
        arms = _lengths(elbows - shoulders) + _lengths(wrists - elbows)
        reaches = _lengths(wrists - shoulders) / np.maximum(arms, 1e-9)
        lifted = (wrists - 0.5 * (middle + hips)) @ up
        raised = _ramp(lifted, RAISE_M)
        away = np.maximum(
            _ramp((wrists - middle) @ forward, FORWARD_M), _ramp(_SIDE * ((wrists - shoulders) @ lateral), SIDEWAYS_M)
        )
        self.weights[:, 0] = raised * away
        self.weights[:, 1] = _ramp(speeds, BEAT_SPEED)
        self._track_holds(reaches, lifted, speeds)
        target = self._target
        target[:] = REST
        target += self.weights[:, 1, None, None] * (BEAT - REST)
        target += self.weights[:, 0, None, None] * (OPEN - target)
        for hand in (0, 1):
            if self.pointing[hand]:
                target[hand] = POINT
        self._angles += self._alpha * (target - self._angles)
        out[:] = shape_rotations(self._angles)

    def _track_holds(self, reaches: np.ndarray, lifted: np.ndarray, speeds: np.ndarray) -> None:
        """Start, go on with or end each hand's hold of an arm stretched out (the wrist above the hip–shoulder
        midpoint: a hanging arm is straight too); one hand points at a time."""
        for hand in (0, 1):
            if self._held[hand] >= self._hold_frames:
                if reaches[hand] < REACH - REACH_SLACK or lifted[hand] < 0.0 or speeds[hand] > 2.0 * HOLD_SPEED:
                    self._held[hand], self.pointing[hand] = 0, False
                continue
            still = reaches[hand] >= REACH and lifted[hand] > 0.0 and speeds[hand] < HOLD_SPEED
            self._held[hand] = self._held[hand] + 1 if still else 0
            if self._held[hand] == self._hold_frames:
                self.pointing[hand] = not self.pointing[1 - hand] and self._rng.random() < POINT_CHANCE
