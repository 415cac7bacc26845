"""Follow-through of the hands: each wrist flexes against the motion of its arm, so a hand trails a stroke and
settles after it, as a relaxed hand does, instead of staying rigidly in line with the forearm.

Per frame, on the raw pose features (before decoding), for each side whose skeleton has a hand joint with a
forearm, an upper arm and a shoulder above it: the arm's rotation relative to the trunk is the product of those
three joints' local rotations; its angular velocity, expressed in the forearm's own frame, is low-passed over
SMOOTH_S, stripped of the twist about the forearm (a hand does not lag a pronation), and turned into a rotation of
the hand about the wrist by minus LAG_S times it, at most MAX_DEG. The hand's local rotation is pre-multiplied by
it. A still arm leaves the hand as generated; nothing but the two hand joints' rotations changes, so wrist and
finger positions, and every statistic computed from them, are untouched. Offline generation and the live stream
run the same steps in the same order (`WristLag.apply`), so they stay equal.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from gesturecast.model.features.motion_features import FeatureLayout
from gesturecast.model.geometry.rotations import sixd_to_matrix
from gesturecast.model.geometry.skeleton import Skeleton

#: How far behind its arm the hand trails (s): the lag rotation is -LAG_S times the arm's angular velocity.
LAG_S = 0.06
#: Time constant (s) of the low-pass on that angular velocity (the hand answers smoothly, with no 30 Hz jitter).
SMOOTH_S = 0.06
#: The largest lag (degrees): a wrist's comfortable flexion and deviation.
MAX_DEG = 20.0


def arm_chains(skeleton: Skeleton) -> list[tuple[int, int, int, int]]:
    """(shoulder, upper arm, forearm, hand) joint indices of each side whose hand joint (a name ending in LeftHand or
    RightHand) has three ancestors."""
    chains = []
    for side in ("Left", "Right"):
        hands = [j for j, name in enumerate(skeleton.names) if name.endswith(f"{side}Hand")]
        if not hands:
            continue
        chain = [hands[0]]
        while len(chain) < 4 and skeleton.parents[chain[-1]] >= 0:
            chain.append(int(skeleton.parents[chain[-1]]))
        if len(chain) == 4:
            hand, forearm, upper, shoulder = chain
            chains.append((shoulder, upper, forearm, hand))
    return chains


def rotation_of(vector: np.ndarray) -> np.ndarray:
    """The rotation matrices (..., 3, 3) of rotation vectors (..., 3) (axis times angle in radians), by Rodrigues."""
    angle = np.sqrt(np.add.reduce(vector * vector, axis=-1))[..., None]
    axis = vector / np.maximum(angle, 1e-12)
    skew = (axis @ _SKEW).reshape(*vector.shape[:-1], 3, 3)
    sin, cos = np.sin(angle)[..., None], np.cos(angle)[..., None]
    return cos * _EYE + sin * skew + (1.0 - cos) * (axis[..., :, None] * axis[..., None, :])


def stack_rows(arrays: Sequence[np.ndarray]) -> np.ndarray:
    """np.stack of per-stream arrays, a view for the one stream of a live frame (stacking one costs more than the
    arithmetic on it)."""
    return arrays[0][None] if len(arrays) == 1 else np.stack(arrays)


def turn_sixd(features: np.ndarray, slots: np.ndarray, turns: np.ndarray) -> None:
    """Pre-multiply the local rotations at `slots` (N, 6) of `features` (..., D) by `turns` (..., N, 3, 3), in place. A
    rotation commutes with the Gram-Schmidt that makes a matrix of the 6-D columns, so the raw columns are turned."""
    lead = features.shape[:-1]
    columns = features[..., slots].reshape(*lead, -1, 2, 3)
    features[..., slots] = (columns @ np.swapaxes(turns, -1, -2)).reshape(*lead, -1, 6)


#: The cross-product (skew) matrix of a vector, flattened, as a linear map of the vector: v @ _SKEW.
_SKEW = np.zeros((3, 9))
_SKEW[[2, 1, 2, 0, 1, 0], [1, 2, 3, 5, 6, 7]] = [-1.0, 1.0, 1.0, -1.0, -1.0, 1.0]
_SKEW.setflags(write=False)
_EYE = np.eye(3)
_EYE.setflags(write=False)
#: The skew part of a rotation matrix, (R[I, J] - R[J, I]) / 2, is sin(angle) times its axis.
_I, _J = np.array([2, 0, 1]), np.array([1, 2, 0])


class WristLag:
    """The follow-through of one stream's hands: `apply` once per frame, in order, to its raw pose features."""

    def __init__(self, layout: FeatureLayout, skeleton: Skeleton, fps: float) -> None:
        chains = arm_chains(skeleton)
        self._joints = np.array(chains, dtype=np.intp).reshape(-1, 4)
        self._slots = np.array([[layout.rotations.start + 6 * j + np.arange(6) for j in c] for c in chains], int)
        self._twist = np.array([_unit(skeleton.offsets[hand]) for *_, hand in chains]).reshape(-1, 3)
        self._fps = fps
        self._alpha = 1.0 - math.exp(-1.0 / (fps * SMOOTH_S))
        self._max = math.radians(MAX_DEG)
        self.reset()

    def reset(self) -> None:
        """No motion seen: the next frame only records where the arms are."""
        self._previous: np.ndarray | None = None
        self._velocity = np.zeros((len(self._slots), 3))

    def apply(self, features: np.ndarray) -> None:
        """One frame: the hands' local rotations in `features` (D,) trail their arms' motion (in place)."""
        WristLag.apply_many([self], features[None])

    @staticmethod
    def apply_many(lags: Sequence[WristLag], features: np.ndarray, local: np.ndarray | None = None) -> None:
        """`apply` of several streams' follow-through (of one layout) at once, row r of `features` (B, D) for lag r:
        one batch of array operations for all of them, each row as `apply` alone computes it. `local`: the rows'
        local rotation matrices (B, J, 3, 3), when the caller has them (the live decode): the arms are read from
        them and the hands turned in them too, which equals decoding the turned features to rounding."""
        first = lags[0]
        if not len(first._slots):
            return
        if local is None:
            matrices = sixd_to_matrix(features[:, first._slots[:, :3]])  # (B, sides, 3, 3, 3): shoulder, upper, fore
        else:
            matrices = local[:, first._joints[:, :3]]
        arm = matrices[:, :, 0] @ matrices[:, :, 1] @ matrices[:, :, 2]
        velocity = stack_rows([lag._velocity for lag in lags])
        seen = [lag._previous is not None for lag in lags]
        if any(seen):
            previous = stack_rows([lag._previous if s else a for lag, s, a in zip(lags, seen, arm)])
            turn = np.swapaxes(previous, -1, -2) @ arm  # this frame's turn, in the forearm's frame
            spin = 0.5 * (turn[..., _I, _J] - turn[..., _J, _I])
            spin -= np.add.reduce(spin * first._twist, axis=-1)[..., None] * first._twist
            moved = velocity + first._alpha * (spin * first._fps - velocity)
            velocity = np.where(np.array(seen)[:, None, None], moved, velocity)
        lag = -LAG_S * velocity
        size = np.sqrt(np.add.reduce(lag * lag, axis=-1))[..., None]
        lag *= np.minimum(1.0, first._max / np.maximum(size, 1e-12))
        turns = rotation_of(lag)
        turn_sixd(features, first._slots[:, 3], turns)
        if local is not None:
            hands = first._joints[:, 3]
            local[:, hands] = turns @ local[:, hands]
        for k, one in enumerate(lags):
            one._previous, one._velocity = arm[k], velocity[k]

    @property
    def lag_degrees(self) -> np.ndarray:
        """The size of each side's current lag rotation (degrees)."""
        size = np.linalg.norm(LAG_S * self._velocity, axis=-1)
        return np.degrees(np.minimum(size, self._max))


def _unit(vector: np.ndarray) -> np.ndarray:
    """`vector` scaled to length 1 (the x axis for a zero vector)."""
    norm = float(np.linalg.norm(vector))
    return vector / norm if norm > 1e-12 else np.array([1.0, 0.0, 0.0])
