"""VMC protocol, Performer side: humanoid bone rotations as OSC bundles for VSeeFace, Warudo, EVMC4U and friends.

Per frame: /VMC/Ext/Root/Pos, one /VMC/Ext/Bone/Pos per humanoid bone (body bones first, fingers in their own
bundles; a stream with procedural fingers, StreamInfo.fingers, adds its 30 finger bones there), then, when the
stream has a face, its bundle: the LeftEye and RightEye bones turned by the gaze, one /VMC/Ext/Blend/Val per
expression (VRM 0.x preset names by default) and one /VMC/Ext/Blend/Apply, then /VMC/Ext/OK 1 and /VMC/Ext/T in
the last bundle.
Each bundle is at most 1400 bytes (a 55-bone bundle is ~4.5 KB and would fragment). Every float is `f` float32 and
every int `i`: EVMC4U drops `d` arguments and stops for good after a too-short message. Coordinates are converted
to Unity's left-handed Y-up frame.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from gesturecast.model.core.expressions import FACE_INDEX, VRM0_NAMES
from gesturecast.model.core.humanoid_bones import is_finger_bone
from gesturecast.stream.wire.addresses import VMC_PORT
from gesturecast.stream.wire.frame import Frame, StreamInfo
from gesturecast.stream.wire.osc_codec import (
    BUNDLE_HEAD,
    BUNDLE_OVERHEAD,
    ELEMENT_OVERHEAD,
    encode_bundle,
    encode_message,
)
from gesturecast.stream.wire.osc_publisher import MAX_DATAGRAM, SendStats, UdpSender
from gesturecast.stream.wire.unity import (
    POSITION_SIGNS,
    QUATERNION_SIGNS,
    TO_XYZW,
    to_unity_positions,
    to_unity_quaternions,
)

ROOT_ADDRESS = "/VMC/Ext/Root/Pos"
BONE_ADDRESS = "/VMC/Ext/Bone/Pos"
OK_ADDRESS = "/VMC/Ext/OK"
TIME_ADDRESS = "/VMC/Ext/T"
BLEND_ADDRESS = "/VMC/Ext/Blend/Val"
APPLY_ADDRESS = "/VMC/Ext/Blend/Apply"
LOADED = 1  # /VMC/Ext/OK argument: the avatar is loaded


POSE_BYTES = 7 * 4  # position xyz + quaternion xyzw, float32 each
#: The bones the gaze turns, sent in the face's bundle.
EYE_BONES = ("LeftEye", "RightEye")
#: The eyes' turn (degrees) that a look expression's value of 1 stands for: the eye model's FULL_LOOK_DEG (the wire
#: layer imports only model/core; test_vmc_eyes.py holds the two equal).
LOOK_DEG = 20.0
#: Rest offsets (m) of the eyes from the head bone of a typical adult (right-handed humanoid axes, +X the avatar's
#: left), for a skeleton without eye bones: receivers apply bone positions as sent.
EYE_REST_OFFSETS = np.array([[0.032, 0.065, 0.055], [-0.032, 0.065, 0.055]])
EYE_REST_OFFSETS.setflags(write=False)
_LOOKS = np.array([FACE_INDEX[name] for name in ("lookLeft", "lookRight", "lookUp", "lookDown")], dtype=np.intp)


def gaze_rotation(face: np.ndarray) -> np.ndarray:
    """The eyes' local rotation (w, x, y, z; right-handed, identity looking ahead) for a frame's face values
    (FACE_NAMES order): the yaw and pitch the look expressions encode (a value of 1 is LOOK_DEG), yaw about
    +Y towards the avatar's own left applied after the pitch about -X (up), as VRM's YXZ look-at order."""
    left, right, up, down = np.clip(face[_LOOKS], 0.0, 1.0)
    half_yaw = math.radians(LOOK_DEG * float(left - right)) / 2.0
    half_pitch = -math.radians(LOOK_DEG * float(up - down)) / 2.0
    cy, sy, cp, sp = math.cos(half_yaw), math.sin(half_yaw), math.cos(half_pitch), math.sin(half_pitch)
    return np.array([cy * cp, cy * sp, sy * cp, -sy * sp])


def pose_rows(position: np.ndarray, rotation_wxyz: np.ndarray) -> np.ndarray:
    """Rows of the 7 floats VMC sends per bone (Unity position xyz, quaternion xyzw), big-endian float32."""
    return np.concatenate((to_unity_positions(position), to_unity_quaternions(rotation_wxyz)), axis=-1).astype(">f4")


def message_prefix(address: str, name: str) -> bytes:
    """The bytes of a `s f f f f f f f` message before its 7 floats (address, type tags, name)."""
    return encode_message(address, name, np.zeros(7))[:-POSE_BYTES]


def pose_messages(prefixes: list[bytes], rows: np.ndarray) -> list[bytes]:
    """Complete one message per prefix with its row of 7 floats, converting all rows in one call."""
    data = rows.tobytes()
    return [prefix + data[POSE_BYTES * i : POSE_BYTES * (i + 1)] for i, prefix in enumerate(prefixes)]


def plan_bundles(sizes: list[int], groups: list[int | None], limit: int = MAX_DATAGRAM) -> list[list[int]]:
    """Pack messages (by index) into bundles <= `limit` bytes; a change of group starts a new bundle.

    A message whose group is None joins whatever bundle is open when it fits (used for /VMC/Ext/OK and T).
    """
    bundles: list[list[int]] = []
    used, current = limit + 1, None
    for index, (size, group) in enumerate(zip(sizes, groups)):
        if BUNDLE_OVERHEAD + ELEMENT_OVERHEAD + size > limit:
            raise ValueError(f"message {index} of {size} bytes cannot fit a {limit}-byte bundle")
        if used + ELEMENT_OVERHEAD + size > limit or (group is not None and group != current):
            bundles.append([])
            used = BUNDLE_OVERHEAD
        current = current if group is None else group
        bundles[-1].append(index)
        used += ELEMENT_OVERHEAD + size
    return bundles


def _conversion_plan(order: np.ndarray, bones: int, with_root: bool) -> tuple[np.ndarray, np.ndarray]:
    """`pose_rows` of a frame's root and humanoid bones (in `order`) as one gather and one product: indices into
    [root_position, root_rotation, humanoid_positions, humanoid_rotations] (flattened, joined) and signs, 7 per row."""
    positions = 7 + 3 * order[:, None] + np.arange(3)
    rotations = 7 + 3 * bones + 4 * order[:, None] + np.array(TO_XYZW)
    rows = np.concatenate([positions, rotations], axis=1)
    if with_root:
        rows = np.concatenate([np.concatenate([np.arange(3), 3 + np.array(TO_XYZW)])[None], rows])
    return rows.reshape(-1), np.tile(np.concatenate([POSITION_SIGNS, QUATERNION_SIGNS]), len(rows))


class _BundleTemplate:
    """The bytes of one bundle of a frame, with the offsets of its variable parts: the 7 floats of each pose
    message, the value of each blend message and the time of /VMC/Ext/T. Filling it costs a copy of the floats
    instead of encoding ~60 messages."""

    def __init__(self, messages: list[bytes], indices: list[int], poses: int, blends: range) -> None:
        """`messages`: all messages of a frame (`poses` pose messages first, the blend messages at `blends`, the
        last is T); `indices`: those of this bundle, in order."""
        self._buffer = bytearray(encode_bundle(messages[index] for index in indices))
        self._view = np.frombuffer(self._buffer, dtype=np.uint8)
        pose_rows, slots, blend_rows, blend_slots, offset = [], [], [], [], len(BUNDLE_HEAD) + 8
        self._time_offset: int | None = None
        for index in indices:
            offset += 4  # the element's size
            end = offset + len(messages[index])
            if index < poses:
                pose_rows.append(index)
                slots.append(np.arange(end - POSE_BYTES, end))
            elif index in blends:
                blend_rows.append(index - blends.start)
                blend_slots.append(np.arange(end - 4, end))
            elif index == len(messages) - 1:
                self._time_offset = end - 4
            offset = end
        self._rows = np.array(pose_rows, dtype=np.intp)
        self._slots = np.array(slots, dtype=np.intp).reshape(len(pose_rows), POSE_BYTES)
        self._blend_rows = np.array(blend_rows, dtype=np.intp)
        self._blend_slots = np.array(blend_slots, dtype=np.intp).reshape(len(blend_rows), 4)

    def fill(self, data: np.ndarray, blends: np.ndarray, time: float) -> bytes:
        """The bundle for pose rows `data` (messages, POSE_BYTES) uint8, blend values `blends` (expressions, 4)
        uint8 and the frame time."""
        self._view[self._slots] = data[self._rows]
        if len(self._blend_rows):
            self._view[self._blend_slots] = blends[self._blend_rows]
        if self._time_offset is not None:
            struct.pack_into(">f", self._buffer, self._time_offset, time)
        return bytes(self._buffer)


class VmcPublisher:
    """Sends each frame's humanoid pose over the VMC protocol to one Marionette (receiver)."""

    def __init__(
        self,
        host: str,
        port: int = VMC_PORT,
        info: StreamInfo | None = None,
        send_positions: bool = True,
        max_datagram: int = MAX_DATAGRAM,
        vrm1_names: bool = False,
    ) -> None:
        """`send_positions=False` leaves out /VMC/Ext/Root/Pos so the receiver keeps the avatar where it is.
        The face's expressions go out under their VRM 0.x preset names (A, I, U, E, O, Blink, LookUp, ...), or
        their VRM 1.0 names (aa, ih, ..., blink, lookUp, ...) with `vrm1_names`; channels without a VRM preset
        (mouthOpen) are not sent.

        Bone messages always carry the rest local offsets (frame.humanoid_positions, frame.finger_positions):
        receivers apply bone positions as they are, zeros would collapse the avatar, and a shorter message breaks
        EVMC4U. When `info.fingers` is set, every frame's finger_rotations go out as those finger bones.

        With a face, LeftEye and RightEye go out in its bundle, turned by the gaze of its look expressions
        (`gaze_rotation`): in the datagram of the expressions they agree with, which has room (the body bundles are
        near the limit, the finger ones absent with --no-fingers). A skeleton's own eye bones are sent there
        instead of with the body, at their rest offsets; without them the eyes sit at EYE_REST_OFFSETS.
        """
        bones = (tuple(info.humanoid_bones) + tuple(info.fingers)) if info is not None else ()
        self._fingers = bool(info.fingers) if info is not None else False
        face = tuple(info.face) if info is not None else ()
        self._eyes = bool(face)
        # a skeleton's own eye bones (in the body's rotations) give way to the gaze's, keeping their rest offsets
        own = {k: bones.index(name) for k, name in enumerate(EYE_BONES) if name in bones}  # eye k -> its bone
        self._eye_slots = np.array(list(own), dtype=np.intp)
        self._eye_sources = np.array(list(own.values()), dtype=np.intp)
        self._eye_positions = EYE_REST_OFFSETS.copy()
        body = [index for index in range(len(bones)) if not (self._eyes and index in own.values())]
        self._order = sorted(body, key=lambda index: is_finger_bone(bones[index]))
        self._names = [bones[index] for index in self._order] + (list(EYE_BONES) if self._eyes else [])
        prefixes = [message_prefix(BONE_ADDRESS, name) for name in self._names]
        groups: list[int | None] = [int(is_finger_bone(name)) for name in self._names[: len(self._order)]]
        groups += [2] * (len(self._names) - len(self._order))
        if send_positions:
            prefixes.insert(0, message_prefix(ROOT_ADDRESS, "root"))
            groups.insert(0, 0)
        self._blend = np.array([k for k, name in enumerate(face) if name in VRM0_NAMES], dtype=np.intp)
        self.blend_names = [name if vrm1_names else VRM0_NAMES[name] for name in face if name in VRM0_NAMES]
        # every message of a frame with zero floats: the templates' bytes (pose floats, blend values and the time
        # are overwritten)
        messages = pose_messages(prefixes, np.zeros((len(prefixes), 7), ">f4"))
        blends = range(len(messages), len(messages) + len(self.blend_names))
        messages += [encode_message(BLEND_ADDRESS, name, 0.0) for name in self.blend_names]
        groups += [2] * len(self.blend_names)
        if self.blend_names:
            messages.append(encode_message(APPLY_ADDRESS))
            groups.append(2)
        messages += [encode_message(OK_ADDRESS, LOADED), encode_message(TIME_ADDRESS, 0.0)]
        self._bundles = [
            _BundleTemplate(messages, bundle, len(prefixes), blends)
            for bundle in plan_bundles([len(m) for m in messages], groups + [None, None], max_datagram)
        ]
        self._gather, self._signs = _conversion_plan(np.array(self._order, dtype=np.intp), len(bones), send_positions)
        self._sender = UdpSender(host, port, "VMC")

    @property
    def stats(self) -> SendStats:
        """Frames, datagrams and bytes sent, and send errors counted so far."""
        return self._sender.stats

    def frame_bundles(self, frame: Frame) -> list[bytes]:
        """Encode one frame as VMC bundles, each <= the datagram limit (the floats written into fixed templates)."""
        positions, rotations = [frame.humanoid_positions.reshape(-1)], [frame.humanoid_rotations.reshape(-1)]
        if self._fingers:
            positions.append(frame.finger_positions.reshape(-1))
            rotations.append(frame.finger_rotations.reshape(-1))
        source = np.concatenate((frame.root_position, frame.root_rotation, *positions, *rotations))
        data = (source[self._gather] * self._signs).astype(">f4").view(np.uint8).reshape(-1, POSE_BYTES)
        if self._eyes:
            self._eye_positions[self._eye_slots] = frame.humanoid_positions[self._eye_sources]
            eyes = pose_rows(self._eye_positions, np.tile(gaze_rotation(frame.face), (len(EYE_BONES), 1)))
            data = np.concatenate((data, eyes.view(np.uint8).reshape(-1, POSE_BYTES)))
        blends = np.clip(frame.face[self._blend], 0.0, 1.0).astype(">f4").view(np.uint8).reshape(-1, 4)
        return [bundle.fill(data, blends, float(frame.time)) for bundle in self._bundles]

    def publish(self, frame: Frame) -> None:
        """Send one frame; send errors are counted in `stats`, never raised."""
        for bundle in self.frame_bundles(frame):
            self._sender.send(bundle)
        self._sender.stats.frames += 1

    def close(self) -> None:
        """Close the socket."""
        self._sender.close()
