"""Unity's humanoid bones, the vocabulary of VMC and VRM: the HumanBodyBones names in enum order, their
hierarchy, and which of them are finger bones."""

from __future__ import annotations

from collections.abc import Mapping

SIDES = ("Left", "Right")
FINGERS = ("Thumb", "Index", "Middle", "Ring", "Little")
FINGER_SEGMENTS = ("Proximal", "Intermediate", "Distal")

# Unity's HumanBodyBones enum, in enum order (0..54, LastBone excluded), exact spelling.
HUMAN_BODY_BONES: tuple[str, ...] = (
    "Hips",
    "LeftUpperLeg",
    "RightUpperLeg",
    "LeftLowerLeg",
    "RightLowerLeg",
    "LeftFoot",
    "RightFoot",
    "Spine",
    "Chest",
    "Neck",
    "Head",
    "LeftShoulder",
    "RightShoulder",
    "LeftUpperArm",
    "RightUpperArm",
    "LeftLowerArm",
    "RightLowerArm",
    "LeftHand",
    "RightHand",
    "LeftToes",
    "RightToes",
    "LeftEye",
    "RightEye",
    "Jaw",
    *(side + finger + segment for side in SIDES for finger in FINGERS for segment in FINGER_SEGMENTS),
    "UpperChest",
)


def is_finger_bone(name: str) -> bool:
    """True for the 30 finger bones of HUMAN_BODY_BONES (VMC sends them in their own bundle)."""
    return any(word in name for word in FINGERS)


def _humanoid_tree() -> tuple[tuple[str, str | None], ...]:
    """Unity's humanoid hierarchy as (bone, parent) pairs, parents first: body, then the fingers."""
    tree: list[tuple[str, str | None]] = [
        ("Hips", None),
        ("Spine", "Hips"),
        ("Chest", "Spine"),
        ("UpperChest", "Chest"),
        ("Neck", "UpperChest"),
        ("Head", "Neck"),
        ("LeftEye", "Head"),
        ("RightEye", "Head"),
        ("Jaw", "Head"),
    ]
    for side in SIDES:
        tree += [
            (side + "Shoulder", "UpperChest"),
            (side + "UpperArm", side + "Shoulder"),
            (side + "LowerArm", side + "UpperArm"),
            (side + "Hand", side + "LowerArm"),
        ]
    for side in SIDES:
        tree += [
            (side + "UpperLeg", "Hips"),
            (side + "LowerLeg", side + "UpperLeg"),
            (side + "Foot", side + "LowerLeg"),
            (side + "Toes", side + "Foot"),
        ]
    for side in SIDES:
        for finger in FINGERS:
            parent = side + "Hand"
            for segment in FINGER_SEGMENTS:
                tree.append((side + finger + segment, parent))
                parent = side + finger + segment
    return tuple(tree)


#: Every HumanBodyBones bone with its parent in Unity's humanoid hierarchy, in topological order.
HUMANOID_TREE: tuple[tuple[str, str | None], ...] = _humanoid_tree()
#: Each bone's parent in HUMANOID_TREE (None for Hips).
TREE_PARENT: Mapping[str, str | None] = dict(HUMANOID_TREE)
