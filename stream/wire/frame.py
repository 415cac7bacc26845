"""What every publisher receives: the fixed stream description and one pose frame."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.core.expressions import FACE_NAMES
from gesturecast.model.core.humanoid_bones import HUMAN_BODY_BONES, is_finger_bone

#: The 30 finger bones (HumanBodyBones order: left then right, thumb to little, proximal to distal).
FINGER_BONES: tuple[str, ...] = tuple(name for name in HUMAN_BODY_BONES if is_finger_bone(name))


@dataclass(frozen=True, eq=False)
class StreamInfo:
    """The description of a stream that never changes while it runs (sent once, in the WebSocket hello)."""

    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    rest_offsets: np.ndarray  # (J, 3) metres, local offset of each joint from its parent
    fps: float
    units: str = "m"
    coordinates: str = "right-handed, Y-up, +Z forward"
    styles: tuple[str, ...] = ()
    humanoid_bones: tuple[str, ...] = field(default=())  # HumanBodyBones names the VMC publisher sends
    face: tuple[str, ...] = ()  # the face channels every frame carries (FACE_NAMES order), none with --no-face
    fingers: tuple[str, ...] = ()  # FINGER_BONES when frames carry procedural fingers (VMC), none with --no-fingers

    def __post_init__(self) -> None:
        offsets = np.array(self.rest_offsets, dtype=np.float64)
        offsets.flags.writeable = False
        object.__setattr__(self, "rest_offsets", offsets)
        check_stream_info(self)

    @property
    def joint_count(self) -> int:
        """Number of joints J of the source skeleton."""
        return len(self.joint_names)


def check_stream_info(info: StreamInfo) -> None:
    """Raise GesturecastError when the parts of a StreamInfo disagree with each other."""
    count = len(info.joint_names)
    if len(info.parents) != count:
        raise GesturecastError(f"skeleton has {count} joint names but {len(info.parents)} parents")
    for index, parent in enumerate(info.parents):
        if not -1 <= parent < index:
            raise GesturecastError(f"joint {info.joint_names[index]!r} has parent {parent}; parents must come first")
    if np.shape(info.rest_offsets) != (count, 3):
        raise GesturecastError(f"rest offsets have shape {np.shape(info.rest_offsets)}, expected ({count}, 3)")
    if not (math.isfinite(info.fps) and info.fps > 0):
        raise GesturecastError(f"frame rate must be a positive number, got {info.fps}")
    unknown = [name for name in info.humanoid_bones if name not in HUMAN_BODY_BONES]
    if unknown:
        raise GesturecastError(f"not Unity HumanBodyBones names: {', '.join(unknown)}")
    if len(set(info.humanoid_bones)) != len(info.humanoid_bones):
        raise GesturecastError("a humanoid bone is listed twice")
    if info.face not in ((), FACE_NAMES):
        raise GesturecastError(f"face channels must be all of {', '.join(FACE_NAMES)} in that order, or none")
    if info.fingers not in ((), FINGER_BONES):
        raise GesturecastError("procedural fingers must be all of the 30 finger bones in HumanBodyBones order, or none")
    if info.fingers and any(is_finger_bone(name) for name in info.humanoid_bones):
        raise GesturecastError("procedural fingers cannot go with humanoid bones that already have fingers")


@dataclass
class Frame:
    """One pose. The producer reuses these arrays for the next frame: publishers must not keep references."""

    index: int  # frame number since the stream started
    time: float  # seconds: timestamp of the audio that produced this pose
    root_position: np.ndarray  # (3,) metres
    root_rotation: np.ndarray  # (4,) quaternion w, x, y, z
    local_rotations: np.ndarray  # (J, 4) quaternions w, x, y, z, relative to the parent joint
    world_positions: np.ndarray  # (J, 3) metres
    humanoid_rotations: np.ndarray  # (H, 4) w, x, y, z normalized humanoid local rotations, right-handed
    humanoid_positions: np.ndarray  # (H, 3) local rest offsets of the humanoid bones, metres, right-handed
    audio_level: float = 0.0
    style: str = ""
    face: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (F,) StreamInfo.face values in [0, 1]
    finger_rotations: np.ndarray | None = None  # (30, 4) w, x, y, z of StreamInfo.fingers, like humanoid_rotations
    finger_positions: np.ndarray | None = None  # (30, 3) their local rest offsets, metres, like humanoid_positions


def allocate_frame(info: StreamInfo) -> Frame:
    """Return a frame of the right shapes for `info`, at rest (identity rotations, zero positions)."""
    joints, bones = info.joint_count, len(info.humanoid_bones)
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    fingers = len(info.fingers)
    return Frame(
        index=0,
        time=0.0,
        root_position=np.zeros(3),
        root_rotation=identity.copy(),
        local_rotations=np.tile(identity, (joints, 1)),
        world_positions=np.zeros((joints, 3)),
        humanoid_rotations=np.tile(identity, (bones, 1)),
        humanoid_positions=np.zeros((bones, 3)),
        face=np.zeros(len(info.face)),
        finger_rotations=np.tile(identity, (fingers, 1)) if fingers else None,
        finger_positions=np.zeros((fingers, 3)) if fingers else None,
    )
