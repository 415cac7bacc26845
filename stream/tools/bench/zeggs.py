"""A ZEGGS-shaped skeleton for `gesturecast bench --skeleton zeggs`, made without the dataset: the take's 75 joints
(names, hierarchy, channel layout: Hips with positions, every joint rotating Z, Y, X; four-joint fingers and the
zero-length `...End` leaves, an End Site on every leaf) with rounded T-pose offsets in centimetres."""

from __future__ import annotations

import numpy as np

from gesturecast.model.geometry.skeleton import POSITION_CHANNELS, Skeleton

ROTATION_CHANNELS = ("Zrotation", "Yrotation", "Xrotation")
_TORSO = (
    ("Hips", "", (0.0, 87.0, 0.0)),
    ("Spine", "Hips", (0.0, 8.8, -2.1)),
    ("Spine1", "Spine", (0.0, 8.8, 0.0)),
    ("Spine2", "Spine1", (0.0, 11.7, 0.0)),
    ("Spine3", "Spine2", (0.0, 11.7, 0.0)),
    ("Neck", "Spine3", (0.0, 17.7, 0.0)),
    ("Neck1", "Neck", (0.0, 5.1, 0.0)),
    ("Head", "Neck1", (0.0, 5.1, 0.0)),
    ("HeadEnd", "Head", (0.0, 11.7, 0.0)),
)
#: Finger name -> (offset of joint 1 from the hand, length of joints 2, 3, 4), for the left hand (+X).
_FINGERS = {
    "Thumb": ((4.0, -2.9, 2.9), 3.4),
    "Index": ((10.0, -0.1, 2.4), 3.3),
    "Middle": ((9.5, 0.1, 0.0), 3.6),
    "Ring": ((8.9, 0.1, -2.3), 3.5),
    "Pinky": ((8.0, -0.2, -4.5), 2.9),
}


def _arm(side: str, sign: float) -> list[tuple[str, str, tuple[float, float, float]]]:
    """Shoulder, arm, forearm, hand, five four-joint fingers and the two End leaves of one side."""
    joints = [
        (f"{side}Shoulder", "Spine3", (sign * 2.6, 11.2, 0.0)),
        (f"{side}Arm", f"{side}Shoulder", (sign * 10.6, 0.0, 0.0)),
        (f"{side}ForeArm", f"{side}Arm", (sign * 29.2, 0.0, 0.0)),
        (f"{side}Hand", f"{side}ForeArm", (sign * 24.3, 0.0, 0.0)),
    ]
    for finger, ((x, y, z), length) in _FINGERS.items():
        name = f"{side}Hand{finger}"
        joints.append((f"{name}1", f"{side}Hand", (sign * x, y, z)))
        joints += [(f"{name}{k}", f"{name}{k - 1}", (sign * length, 0.0, 0.0)) for k in (2, 3, 4)]
    ends = [(f"{side}ForeArmEnd", f"{side}Hand", (0.0, 0.0, 0.0)), (f"{side}ArmEnd", f"{side}ForeArm", (0.0, 0.0, 0.0))]
    return joints + ends


def _leg(side: str, sign: float) -> list[tuple[str, str, tuple[float, float, float]]]:
    """Up-leg, leg, foot, toe and the three End leaves of one side."""
    return [
        (f"{side}UpLeg", "Hips", (sign * 11.3, 0.0, 0.0)),
        (f"{side}Leg", f"{side}UpLeg", (0.0, -38.2, 0.0)),
        (f"{side}Foot", f"{side}Leg", (0.0, -39.9, 0.0)),
        (f"{side}ToeBase", f"{side}Foot", (0.0, 0.0, 15.3)),
        (f"{side}ToeBaseEnd", f"{side}ToeBase", (0.0, 0.0, 7.4)),
        (f"{side}LegEnd", f"{side}Foot", (0.0, 0.0, 0.0)),
        (f"{side}UpLegEnd", f"{side}Leg", (0.0, 0.0, 0.0)),
    ]


def zeggs_like_skeleton() -> Skeleton:
    """The 75-joint ZEGGS hierarchy in the take's joint order, with rounded offsets (costs do not depend on them)."""
    table = list(_TORSO) + _arm("Right", -1.0) + _arm("Left", 1.0) + _leg("Right", -1.0) + _leg("Left", 1.0)
    names = [name for name, _, _ in table]
    parents = [names.index(parent) if parent else -1 for _, parent, _ in table]
    channels = [POSITION_CHANNELS + ROTATION_CHANNELS if not parent else ROTATION_CHANNELS for _, parent, _ in table]
    leaves = [j for j in range(len(names)) if j not in parents]
    return Skeleton(
        names=tuple(names),
        parents=tuple(parents),
        offsets=np.array([o for _, _, o in table]),
        channels=tuple(channels),
        end_sites=tuple((j, (0.0, 0.0, 0.0)) for j in leaves),
    )
