"""The procedural corpus's humanoid: Unity HumanBodyBones names, T-pose rest, Y-up, +Z forward, centimetres.

The character faces +Z, so its left side is +X. Every joint rotates with "Zrotation Xrotation Yrotation"
(Euler order ZXY); the Hips also carry position channels. Zero rotations are the T-pose, which makes
retargeting to VMC/VRM the identity map.
"""

from __future__ import annotations

import numpy as np

from gesturecast.model.geometry.skeleton import POSITION_CHANNELS, Skeleton

ROTATION_CHANNELS = ("Zrotation", "Xrotation", "Yrotation")
#: Euler order of every rotation channel of the humanoid.
ROTATION_ORDER = "ZXY"

_TORSO = (
    ("Hips", None, (0.0, 95.0, 0.0)),
    ("Spine", "Hips", (0.0, 8.0, 0.0)),
    ("Chest", "Spine", (0.0, 12.0, 0.0)),
    ("UpperChest", "Chest", (0.0, 12.0, 0.0)),
    ("Neck", "UpperChest", (0.0, 16.0, -1.0)),
    ("Head", "Neck", (0.0, 10.0, 1.0)),
)
_ARM = (
    ("Shoulder", "UpperChest", (3.0, 12.0, -1.0)),
    ("UpperArm", "Shoulder", (13.0, 0.0, 0.0)),
    ("LowerArm", "UpperArm", (28.0, 0.0, 0.0)),
    ("Hand", "LowerArm", (25.0, 0.0, 0.0)),
)
_LEG = (
    ("UpperLeg", "Hips", (9.0, -6.0, 0.0)),
    ("LowerLeg", "UpperLeg", (0.0, -42.0, 0.0)),
    ("Foot", "LowerLeg", (0.0, -40.0, 0.0)),
    ("Toes", "Foot", (0.0, -6.0, 13.0)),
)
_END_SITES = {"Head": (0.0, 17.0, 0.0), "Hand": (18.0, 0.0, 0.0), "Toes": (0.0, 0.0, 6.0)}


def _sided(
    parts: tuple[tuple[str, str | None, tuple[float, float, float]], ...], side: str
) -> list[tuple[str, str | None, tuple[float, float, float]]]:
    """Name a limb's joints for one side ('Left' keeps +X offsets, 'Right' mirrors them)."""
    sign = 1.0 if side == "Left" else -1.0
    limb = {name for name, _, _ in parts}
    return [
        (side + name, (side + parent) if parent in limb else parent, (sign * off[0] + 0.0, off[1], off[2]))
        for name, parent, off in parts
    ]


def _joint_table() -> list[tuple[str, str | None, tuple[float, float, float]]]:
    """All joints in topological order: torso, arms (left, right), legs (left, right)."""
    return list(_TORSO) + _sided(_ARM, "Left") + _sided(_ARM, "Right") + _sided(_LEG, "Left") + _sided(_LEG, "Right")


def humanoid_skeleton() -> Skeleton:
    """The ≈170 cm T-pose humanoid (23 joints, no fingers) that the procedural corpus animates."""
    table = _joint_table()
    names = [name for name, _, _ in table]
    parents = [names.index(parent) if parent else -1 for _, parent, _ in table]
    channels = [
        POSITION_CHANNELS + ROTATION_CHANNELS if parent is None else ROTATION_CHANNELS for _, parent, _ in table
    ]
    end_sites = []
    for j, name in enumerate(names):
        for suffix, offset in _END_SITES.items():
            if name.endswith(suffix):
                sign = -1.0 if name.startswith("Right") else 1.0
                end_sites.append((j, (sign * offset[0] + 0.0, offset[1], offset[2])))
    return Skeleton(
        names=tuple(names),
        parents=tuple(parents),
        offsets=np.array([off for _, _, off in table], dtype=np.float64),
        channels=tuple(channels),
        end_sites=tuple(end_sites),
    )
