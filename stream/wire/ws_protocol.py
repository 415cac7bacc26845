"""The WebSocket protocol, without I/O: the JSON hello, the binary frame layout, and client control messages.

Binary frame (little-endian), one WebSocket binary message per pose:
    header, 24 bytes: magic b"GCF1", uint32 frame index (wraps at 2**32), float64 time (s), uint16 J, uint16 H,
    float32 audio level
    then float32: root position (3), root rotation w,x,y,z (4), joint local rotations w,x,y,z (J*4),
    joint world positions in metres (J*3), humanoid local rotations w,x,y,z (H*4).
Size = 24 + 4 * (7 + 7J + 4H) bytes. The hello (JSON text, first message) describes the same layout.
Face: a client that connects with `?face=1` (and a stream that has a face) gets the face too: its hello lists the
channels under "face" (VRM 1.0 expression names, model/core/expressions.py) and describes frames with the magic
b"GCF2", which are the GCF1 frame followed by float32 face values (F, in [0, 1]), 24 + 4 * (7 + 7J + 4H + F) bytes.
Fingers: a client that connects with `?fingers=1` (and a stream with procedural fingers) gets them too: its hello
lists the 30 finger bones under "fingers" (Unity HumanBodyBones names, frame.FINGER_BONES), each one's parent under
"finger_parents" (the humanoid hand, LeftHand or RightHand, for a proximal bone, else the finger's previous bone) and
its rest offset from that parent under "finger_rest_offsets" (30 x 3, in the hello's units, normalized humanoid axes:
the T-pose, right-handed, +X the character's left; a typical adult hand, the positions VMC sends), so a client can
place them from its hand's world transform; it describes frames with the magic b"GCF3": the GCF1 frame, then the
face values when the client also asked for the face (F of them, the hello's "face"; none otherwise), then the finger
local rotations w,x,y,z (N*4, N = 30, normalized humanoid axes like the humanoid rotations),
24 + 4 * (7 + 7J + 4H + F + 4N) bytes. So: neither asked: GCF1; face only: GCF2; fingers
(with or without the face): GCF3, whose hello says whether "face" is there.
Any other client gets exactly the GCF1 hello and frames, as before the face and the fingers existed.
Control messages (JSON text from a client, at most 4096 bytes):
    {"type": "style", "name": str}           {"type": "blend", "name": str, "weight": 0..1}
    {"type": "variation", "seed": int, "temperature": float}   {"type": "pause", "paused": bool}
    {"type": "energy", "value": 0..1.5}      {"type": "mouth_gain", "value": 0..2}
    {"type": "gaze", "x": -1..1, "y": -1..1}
A style or blend names one of the hello's styles; any other name is refused with {"type": "error", "message": str}
to that client alone (a name is never a file path: the server opens no file on a client's behalf). Energy scales
the gestures about the rest pose (0: still, 1: as generated); mouth_gain multiplies the mouth's opening and visemes;
gaze is the point the eyes hold instead of the camera (x towards the avatar's own left, y up; 0, 0 the camera).
A value out of its range is refused with the same error message.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field

import numpy as np

from gesturecast.model.core.humanoid_bones import TREE_PARENT
from gesturecast.stream.wire.frame import FINGER_BONES, Frame, StreamInfo

PROTOCOL_VERSION = 1
MAGIC = b"GCF1"
FACE_MAGIC = b"GCF2"  # a GCF1 frame followed by the face values
FINGERS_MAGIC = b"GCF3"  # a GCF1 frame followed by the face values (when asked for) and the finger rotations
HEADER = struct.Struct("<4sIdHHf")
MAX_CONTROL_BYTES = 4096
MAX_NAME_LENGTH = 128
MAX_SEED = 2**63 - 1
MAX_TEMPERATURE = 10.0
MAX_ENERGY = 1.5
MAX_MOUTH_GAIN = 2.0
MAX_GAZE = 1.0  # each gaze coordinate lies in [-MAX_GAZE, MAX_GAZE]
MAX_BRACKETS = 32  # '[' and '{' in one control message, names included
#: The control types a client may send, in the order the hello lists them.
CONTROL_TYPES = ("style", "blend", "variation", "pause", "energy", "mouth_gain", "gaze")

# Rest offsets (m) of a typical adult left hand's finger bones from their parents (the right: x negated), thumb to
# little, proximal from the hand bone: receivers apply bone positions as sent, and the source skeleton has none.
_LEFT_OFFSETS = np.array(
    [
        [[0.025, -0.01, 0.025], [0.025, 0.0, 0.025], [0.02, 0.0, 0.02]],
        [[0.09, 0.0, 0.025], [0.04, 0.0, 0.0], [0.025, 0.0, 0.0]],
        [[0.095, 0.0, 0.005], [0.045, 0.0, 0.0], [0.028, 0.0, 0.0]],
        [[0.09, 0.0, -0.015], [0.04, 0.0, 0.0], [0.026, 0.0, 0.0]],
        [[0.08, 0.0, -0.033], [0.03, 0.0, 0.0], [0.02, 0.0, 0.0]],
    ]
)
#: (30, 3) rest offsets of FINGER_BONES from their parents (FINGER_PARENTS), metres, normalized humanoid axes
#: (right-handed): what VMC sends as their positions and the fingers' hello gives.
FINGER_REST_OFFSETS = np.concatenate([_LEFT_OFFSETS, _LEFT_OFFSETS * [-1.0, 1.0, 1.0]]).reshape(-1, 3)
FINGER_REST_OFFSETS.setflags(write=False)
#: The parent of each of FINGER_BONES in Unity's humanoid tree: its hand, or the finger's previous bone.
FINGER_PARENTS: tuple[str, ...] = tuple(str(TREE_PARENT[name]) for name in FINGER_BONES)


class ProtocolError(ValueError):
    """A message from a client (or a frame) that breaks the protocol; the text says why."""


@dataclass(frozen=True)
class StyleControl:
    """Switch to the named style (crossfaded by the generator)."""

    name: str


@dataclass(frozen=True)
class BlendControl:
    """Blend the named style in with `weight` in [0, 1]."""

    name: str
    weight: float


@dataclass(frozen=True)
class VariationControl:
    """Sample the style embedding with this seed, its spread scaled by `temperature` (0 = the mean)."""

    seed: int
    temperature: float


@dataclass(frozen=True)
class PauseControl:
    """Pause (True) or resume (False) the motion."""

    paused: bool


@dataclass(frozen=True)
class EnergyControl:
    """Scale the gestures about the rest pose by `value` in [0, MAX_ENERGY] (ramped by the generator)."""

    value: float


@dataclass(frozen=True)
class MouthGainControl:
    """Multiply the mouth's opening and visemes by `value` in [0, MAX_MOUTH_GAIN]."""

    value: float


@dataclass(frozen=True)
class GazeControl:
    """Hold the point (`x` towards the avatar's own left, `y` up, each in [-MAX_GAZE, MAX_GAZE]) instead of the
    camera."""

    x: float
    y: float


Control = StyleControl | BlendControl | VariationControl | PauseControl | EnergyControl | MouthGainControl | GazeControl


@dataclass(frozen=True)
class DecodedFrame:
    """A binary frame read back (for tests and Python clients)."""

    index: int
    time: float
    audio_level: float
    root_position: np.ndarray
    root_rotation: np.ndarray
    local_rotations: np.ndarray
    world_positions: np.ndarray
    humanoid_rotations: np.ndarray
    face: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    finger_rotations: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))


_BODY_FIELDS = (
    ("root_position", ("3",)),
    ("root_rotation", ("4",)),
    ("local_rotations", ("J", "4")),
    ("world_positions", ("J", "3")),
    ("humanoid_rotations", ("H", "4")),
)


def frame_size(joints: int, humanoid: int) -> int:
    """Bytes of one binary frame for J joints and H humanoid bones."""
    return HEADER.size + 4 * (7 + 7 * joints + 4 * humanoid)


def frame_magic(face: bool, fingers: bool) -> bytes:
    """The magic of the frames a client gets: GCF3 with the fingers, else GCF2 with the face, else GCF1."""
    return FINGERS_MAGIC if fingers else FACE_MAGIC if face else MAGIC


def binary_layout(info: StreamInfo, face: bool = False, fingers: bool = False) -> dict[str, object]:
    """The binary frame layout as JSON-able data, for the hello (with the face values when `face`, the finger
    rotations when `fingers`)."""
    body = [{"name": name, "type": "float32", "shape": list(shape)} for name, shape in _BODY_FIELDS]
    extra = 0
    if face:
        body.append({"name": "face", "type": "float32", "shape": [len(info.face)]})
        extra += len(info.face)
    if fingers:
        body.append({"name": "finger_rotations", "type": "float32", "shape": [len(info.fingers), 4]})
        extra += 4 * len(info.fingers)
    return {
        "endianness": "little",
        "magic": frame_magic(face, fingers).decode("ascii"),
        "header_bytes": HEADER.size,
        "header": [
            {"name": "magic", "type": "bytes", "count": 4},
            {"name": "index", "type": "uint32"},
            {"name": "time", "type": "float64", "unit": "s"},
            {"name": "joint_count", "type": "uint16"},
            {"name": "humanoid_count", "type": "uint16"},
            {"name": "audio_level", "type": "float32"},
        ],
        "body": body,
        "quaternion_order": "wxyz",
        "frame_bytes": frame_size(info.joint_count, len(info.humanoid_bones)) + 4 * extra,
    }


def hello_message(info: StreamInfo, face: bool = False, fingers: bool = False) -> str:
    """The JSON text a client receives first: skeleton, units, rate, conventions, styles and frame layout; with
    `face` (a client that asked for it, on a stream that has one) also the face channels, and with `fingers` (the
    same for procedural fingers) the finger bones, their parents and rest offsets, in GCF2 or GCF3 frames."""
    face, fingers = face and bool(info.face), fingers and bool(info.fingers)
    extra: dict[str, object] = {"face": list(info.face)} if face else {}
    if fingers:
        extra["fingers"] = list(info.fingers)
        extra["finger_parents"] = list(FINGER_PARENTS)
        extra["finger_rest_offsets"] = FINGER_REST_OFFSETS.round(6).tolist()
    return json.dumps(
        {
            "type": "hello",
            "version": PROTOCOL_VERSION,
            "joint_names": list(info.joint_names),
            "parents": list(info.parents),
            "rest_offsets": np.asarray(info.rest_offsets, dtype=float).round(6).tolist(),
            "units": info.units,
            "fps": info.fps,
            "coordinates": info.coordinates,
            "styles": list(info.styles),
            "humanoid_bones": list(info.humanoid_bones),
            "binary": binary_layout(info, face, fingers),
            "controls": list(CONTROL_TYPES),
            **extra,
        },
        allow_nan=False,
    )


def style_message(name: str) -> str:
    """The JSON text sent to every client when the frames' style changes."""
    return json.dumps({"type": "style", "name": name})


def error_message(text: str) -> str:
    """The JSON text sent to one client whose control was refused, saying why."""
    return json.dumps({"type": "error", "message": text})


def encode_frame(frame: Frame) -> bytes:
    """Encode one frame in the binary layout above (little-endian)."""
    joints, humanoid = len(frame.local_rotations), len(frame.humanoid_rotations)
    header = HEADER.pack(MAGIC, frame.index & 0xFFFFFFFF, frame.time, joints, humanoid, frame.audio_level)
    body = np.concatenate(
        (
            np.ravel(frame.root_position),
            np.ravel(frame.root_rotation),
            np.ravel(frame.local_rotations),
            np.ravel(frame.world_positions),
            np.ravel(frame.humanoid_rotations),
        ),
        dtype="<f4",
        casting="same_kind",
    )
    return header + body.tobytes()


def face_frame(data: bytes, face: np.ndarray) -> bytes:
    """The GCF2 frame of an encoded GCF1 frame `data` and the frame's face values."""
    return FACE_MAGIC + data[4:] + np.clip(face, 0.0, 1.0).astype("<f4").tobytes()


def fingers_frame(data: bytes, face: np.ndarray | None, fingers: np.ndarray) -> bytes:
    """The GCF3 frame of an encoded GCF1 frame `data`, the frame's face values (None: a client that did not ask for
    the face) and its finger rotations (N, 4)."""
    values = b"" if face is None else np.clip(face, 0.0, 1.0).astype("<f4").tobytes()
    return FINGERS_MAGIC + data[4:] + values + np.ravel(fingers).astype("<f4").tobytes()


def decode_frame(data: bytes, face_count: int = 0, finger_count: int = 0) -> DecodedFrame:
    """Decode a binary frame whose hello listed `face_count` face channels and `finger_count` finger bones (GCF3
    when `finger_count` is not 0, else GCF2 when `face_count` is not 0, else GCF1); raises ProtocolError on a wrong
    magic or length."""
    if len(data) < HEADER.size:
        raise ProtocolError(f"frame of {len(data)} bytes is shorter than its {HEADER.size}-byte header")
    magic, index, time, joints, humanoid, level = HEADER.unpack_from(data)
    if magic != frame_magic(bool(face_count), bool(finger_count)):
        raise ProtocolError(f"bad magic {magic!r}")
    expected = frame_size(joints, humanoid) + 4 * (face_count + 4 * finger_count)
    if len(data) != expected:
        raise ProtocolError(f"frame of {len(data)} bytes, expected {expected} for J={joints}")
    values = np.frombuffer(data, dtype="<f4", offset=HEADER.size).astype(np.float32)
    bounds = np.cumsum([0, 3, 4, 4 * joints, 3 * joints, 4 * humanoid, face_count, 4 * finger_count])
    parts = [values[a:b] for a, b in zip(bounds[:-1], bounds[1:])]
    return DecodedFrame(
        index=index,
        time=time,
        audio_level=level,
        root_position=parts[0],
        root_rotation=parts[1],
        local_rotations=parts[2].reshape(joints, 4),
        world_positions=parts[3].reshape(joints, 3),
        humanoid_rotations=parts[4].reshape(humanoid, 4),
        face=parts[5],
        finger_rotations=parts[6].reshape(finger_count, 4),
    )


def parse_control(text: str | bytes) -> Control | None:
    """Validate one control message from a client; None for an empty/keepalive message, ProtocolError if bad."""
    if not isinstance(text, str):
        raise ProtocolError("control messages are JSON text, not binary")
    if len(text.encode("utf-8", "surrogatepass")) > MAX_CONTROL_BYTES:
        raise ProtocolError(f"control message over {MAX_CONTROL_BYTES} bytes")
    if not text.strip():
        return None
    message = _load_json(text)
    kind = message.get("type")
    builders = dict(zip(CONTROL_TYPES, (_style, _blend, _variation, _pause, _energy, _mouth_gain, _gaze)))
    if not isinstance(kind, str) or kind not in builders:
        raise ProtocolError(f"unknown control type {kind!r}; expected one of {', '.join(builders)}")
    return builders[kind](message)


def _load_json(text: str) -> dict[str, object]:
    """Parse a JSON object, refusing NaN/Infinity and over-deep nesting (counted first: that is cheap,
    while the parser's own recursion limit costs a traceback's worth of work per hostile message)."""
    if text.count("[") + text.count("{") > MAX_BRACKETS:
        raise ProtocolError(f"more than {MAX_BRACKETS} brackets: a control message is a flat JSON object")
    try:
        message = json.loads(text, parse_constant=_refuse_constant)
    except (ValueError, RecursionError) as exc:
        raise ProtocolError(f"not valid JSON: {exc}") from None
    if not isinstance(message, dict):
        raise ProtocolError("a control message is a JSON object")
    return message


def _refuse_constant(name: str) -> float:
    """json.loads hook: NaN and Infinity are not JSON."""
    raise ValueError(f"{name} is not allowed")


def _check_keys(message: dict[str, object], keys: set[str]) -> None:
    """Refuse missing or unexpected fields."""
    present = set(message) - {"type"}
    if present != keys:
        missing, extra = sorted(keys - present), sorted(present - keys)
        raise ProtocolError(f"{message['type']}: missing {missing or 'nothing'}, unexpected {extra or 'nothing'}")


def _name(message: dict[str, object]) -> str:
    """A style name: a non-empty string of printable characters, not too long."""
    name = message["name"]
    if not isinstance(name, str) or not name or len(name) > MAX_NAME_LENGTH or not name.isprintable():
        raise ProtocolError(f"name must be a printable string of 1..{MAX_NAME_LENGTH} characters")
    return name


def _number(message: dict[str, object], key: str, low: float, high: float, label: str | None = None) -> float:
    """A finite number (not a bool) within [low, high]; the error names it `label` (default: `key`)."""
    value = message[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
        raise ProtocolError(f"{label or key} must be a number in [{low}, {high}]")  # NaN fails the range test too
    return float(value)


def _style(message: dict[str, object]) -> StyleControl:
    """{"type": "style", "name": str}."""
    _check_keys(message, {"name"})
    return StyleControl(_name(message))


def _blend(message: dict[str, object]) -> BlendControl:
    """{"type": "blend", "name": str, "weight": number in [0, 1]}."""
    _check_keys(message, {"name", "weight"})
    return BlendControl(_name(message), _number(message, "weight", 0.0, 1.0))


def _variation(message: dict[str, object]) -> VariationControl:
    """{"type": "variation", "seed": int >= 0, "temperature": number in [0, MAX_TEMPERATURE]}."""
    _check_keys(message, {"seed", "temperature"})
    seed = message["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise ProtocolError(f"seed must be an integer in [0, {MAX_SEED}]")
    return VariationControl(seed, _number(message, "temperature", 0.0, MAX_TEMPERATURE))


def _pause(message: dict[str, object]) -> PauseControl:
    """{"type": "pause", "paused": bool}."""
    _check_keys(message, {"paused"})
    paused = message["paused"]
    if not isinstance(paused, bool):
        raise ProtocolError("paused must be true or false")
    return PauseControl(paused)


def _energy(message: dict[str, object]) -> EnergyControl:
    """{"type": "energy", "value": number in [0, MAX_ENERGY]}."""
    _check_keys(message, {"value"})
    return EnergyControl(_number(message, "value", 0.0, MAX_ENERGY, "energy value"))


def _mouth_gain(message: dict[str, object]) -> MouthGainControl:
    """{"type": "mouth_gain", "value": number in [0, MAX_MOUTH_GAIN]}."""
    _check_keys(message, {"value"})
    return MouthGainControl(_number(message, "value", 0.0, MAX_MOUTH_GAIN, "mouth_gain value"))


def _gaze(message: dict[str, object]) -> GazeControl:
    """{"type": "gaze", "x": number in [-MAX_GAZE, MAX_GAZE], "y": the same}."""
    _check_keys(message, {"x", "y"})
    return GazeControl(
        _number(message, "x", -MAX_GAZE, MAX_GAZE, "gaze x"), _number(message, "y", -MAX_GAZE, MAX_GAZE, "gaze y")
    )
