"""What every publisher receives: the fixed stream description, one pose frame, and address parsing."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gesturecast.model.core.errors import GesturecastError

# Unity's HumanBodyBones enum, in enum order (0..54, LastBone excluded), exact spelling.
HUMAN_BODY_BONES: tuple[str, ...] = (
    "Hips", "LeftUpperLeg", "RightUpperLeg", "LeftLowerLeg", "RightLowerLeg", "LeftFoot", "RightFoot",
    "Spine", "Chest", "Neck", "Head", "LeftShoulder", "RightShoulder", "LeftUpperArm", "RightUpperArm",
    "LeftLowerArm", "RightLowerArm", "LeftHand", "RightHand", "LeftToes", "RightToes", "LeftEye", "RightEye",
    "Jaw",
    "LeftThumbProximal", "LeftThumbIntermediate", "LeftThumbDistal",
    "LeftIndexProximal", "LeftIndexIntermediate", "LeftIndexDistal",
    "LeftMiddleProximal", "LeftMiddleIntermediate", "LeftMiddleDistal",
    "LeftRingProximal", "LeftRingIntermediate", "LeftRingDistal",
    "LeftLittleProximal", "LeftLittleIntermediate", "LeftLittleDistal",
    "RightThumbProximal", "RightThumbIntermediate", "RightThumbDistal",
    "RightIndexProximal", "RightIndexIntermediate", "RightIndexDistal",
    "RightMiddleProximal", "RightMiddleIntermediate", "RightMiddleDistal",
    "RightRingProximal", "RightRingIntermediate", "RightRingDistal",
    "RightLittleProximal", "RightLittleIntermediate", "RightLittleDistal",
    "UpperChest",
)

_FINGER_WORDS = ("Thumb", "Index", "Middle", "Ring", "Little")


def is_finger_bone(name: str) -> bool:
    """True for the 30 finger bones of HUMAN_BODY_BONES (VMC sends them in their own bundle)."""
    return any(word in name for word in _FINGER_WORDS)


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


def allocate_frame(info: StreamInfo) -> Frame:
    """Return a frame of the right shapes for `info`, at rest (identity rotations, zero positions)."""
    joints, bones = info.joint_count, len(info.humanoid_bones)
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    return Frame(
        index=0,
        time=0.0,
        root_position=np.zeros(3),
        root_rotation=identity.copy(),
        local_rotations=np.tile(identity, (joints, 1)),
        world_positions=np.zeros((joints, 3)),
        humanoid_rotations=np.tile(identity, (bones, 1)),
        humanoid_positions=np.zeros((bones, 3)),
    )


def parse_hostport(text: str, default_host: str, default_port: int) -> tuple[str, int]:
    """Parse "HOST:PORT", "HOST", ":PORT", "PORT" or "[IPv6]:PORT" into (host, port), filling in the defaults."""
    value = text.strip()
    host, port_text = default_host, ""
    if value.startswith("["):
        end = value.find("]")
        rest = value[end + 1 :] if end > 0 else "?"
        if rest and not rest.startswith(":"):
            raise GesturecastError(f"{text!r}: expected [IPv6-ADDRESS]:PORT")
        host, port_text = value[1:end], rest[1:]
    elif value.isdigit():
        port_text = value
    elif value.count(":") == 1:
        host_part, port_text = value.split(":")
        host = host_part or default_host
    elif ":" in value:
        host = value  # a bare IPv6 address
    elif value:
        host = value
    if not host:
        raise GesturecastError(f"{text!r}: empty host name")
    if not port_text:
        return host, default_port
    return host, _parse_port(text, port_text)


def _parse_port(text: str, port_text: str) -> int:
    """Return the port number in `port_text`, or raise a GesturecastError naming the whole `text`."""
    if not port_text.isdigit():
        raise GesturecastError(f"{text!r}: port {port_text!r} is not a number")
    port = int(port_text)
    if not 0 < port < 65536:
        raise GesturecastError(f"{text!r}: port {port} is outside 1..65535")
    return port
