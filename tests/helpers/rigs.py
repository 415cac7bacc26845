"""Humanoid motion put on other rigs, for the retargeting tests: the same joint rotations on a Mixamo-named skeleton
of other proportions, so that retargeting it back must give the humanoid motion again."""

from __future__ import annotations

import numpy as np

from gesturecast.model.geometry.skeleton import Motion, Skeleton

#: Humanoid joint -> Mixamo joint, where the names differ.
MIXAMO = {"Chest": "Spine1", "UpperChest": "Spine2"} | {
    side + humanoid: side + mixamo
    for side in ("Left", "Right")
    for humanoid, mixamo in (
        ("UpperArm", "Arm"),
        ("LowerArm", "ForeArm"),
        ("UpperLeg", "UpLeg"),
        ("LowerLeg", "Leg"),
        ("Toes", "ToeBase"),
    )
}


def as_mixamo(motion: Motion, prefix: str = "mixamorig:", scale: float = 0.8) -> Motion:
    """A humanoid motion on a Mixamo-named rig: `scale` times the size with upper arms 1.2 times longer still, root
    offset zero (the height is in the root's channels) and toe tips on the floor, as Mixamo's are."""
    s = motion.skeleton
    stretch = np.ones(s.num_joints)
    stretch[[s.index("LeftLowerArm"), s.index("RightLowerArm")]] = 1.2
    offsets = s.offsets * scale * stretch[:, None]
    offsets[0] = 0.0
    floor = {s.index(side + "Toes"): np.array([0.0, -1.0, 0.0]) for side in ("Left", "Right")}
    ends = tuple((j, tuple((np.array(end) + floor.get(j, 0.0)) * scale)) for j, end in s.end_sites)
    names = tuple(prefix + MIXAMO.get(n, n) for n in s.names)
    positions = np.broadcast_to(offsets, motion.positions.shape).copy()
    positions[:, 0] = motion.positions[:, 0] * scale
    return Motion(Skeleton(names, s.parents, offsets, s.channels, ends), motion.rotations, positions, motion.fps)
