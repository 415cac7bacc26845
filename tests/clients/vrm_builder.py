"""Small humanoid avatars written as .vrm files (glTF 2.0 binary with the VRMC_vrm 1.0 or the VRM 0.x extension)
for the viewer's VRM preview tests: a T-pose skeleton, optionally with box meshes on its bones and a face mesh
whose morph targets the VRM's expressions bind (VRM 1.0 `expressions`, VRM 0.x `blendShapeMaster`)."""

from __future__ import annotations

import json
from typing import Any

import numpy as np

Avatar = tuple[tuple[str, str | None, tuple[float, float, float]], ...]

# A small humanoid in the T-pose of VRM 1.0 (character faces +Z, its left on +X), metres: bone, parent, offset.
AVATAR: Avatar = (
    ("Hips", None, (0.0, 0.95, 0.0)),
    ("Spine", "Hips", (0.0, 0.1, 0.0)),
    ("Chest", "Spine", (0.0, 0.12, 0.0)),
    ("UpperChest", "Chest", (0.0, 0.12, 0.0)),
    ("Neck", "UpperChest", (0.0, 0.12, 0.0)),
    ("Head", "Neck", (0.0, 0.1, 0.0)),
    *(
        (f"{side}{name}", f"{side}{parent}" if parent != "UpperChest" else parent, (sign * x, y, z))
        for side, sign in (("Left", 1.0), ("Right", -1.0))
        for name, parent, (x, y, z) in (
            ("Shoulder", "UpperChest", (0.04, 0.08, 0.0)),
            ("UpperArm", "Shoulder", (0.1, 0.0, 0.0)),
            ("LowerArm", "UpperArm", (0.26, 0.0, 0.0)),
            ("Hand", "LowerArm", (0.24, 0.0, 0.0)),
            ("ThumbProximal", "Hand", (0.02, 0.0, 0.02)),
            ("ThumbIntermediate", "ThumbProximal", (0.03, 0.0, 0.01)),
            ("ThumbDistal", "ThumbIntermediate", (0.025, 0.0, 0.0)),
        )
    ),
    *(
        (f"{side}{name}", f"{side}{parent}" if parent != "Hips" else parent, (sign * x, y, z))
        for side, sign in (("Left", 1.0), ("Right", -1.0))
        for name, parent, (x, y, z) in (
            ("UpperLeg", "Hips", (0.09, -0.05, 0.0)),
            ("LowerLeg", "UpperLeg", (0.0, -0.42, 0.0)),
            ("Foot", "LowerLeg", (0.0, -0.42, 0.0)),
            ("Toes", "Foot", (0.0, -0.05, 0.12)),
        )
    ),
)
#: AVATAR with the index, middle, ring and little fingers of both hands too (the middle finger straight along the
#: hand, so that a T-pose avatar's hand keeps an identity rest calibration).
FINGERED_AVATAR: Avatar = AVATAR + tuple(
    (f"{side}{finger}{segment}", f"{side}{parent}", (sign * x, 0.0, z))
    for side, sign in (("Left", 1.0), ("Right", -1.0))
    for finger, z in (("Index", 0.02), ("Middle", 0.0), ("Ring", -0.015), ("Little", -0.03))
    for segment, parent, x, z in (
        ("Proximal", "Hand", 0.08, z),
        ("Intermediate", f"{finger}Proximal", 0.035, 0.0),
        ("Distal", f"{finger}Intermediate", 0.025, 0.0),
    )
)
#: AVATAR with eye bones, in front of the head and either side of its middle.
EYED_AVATAR: Avatar = AVATAR + (("LeftEye", "Head", (0.03, 0.07, 0.06)), ("RightEye", "Head", (-0.03, 0.07, 0.06)))
#: The look-at range maps build_vrm writes: the eyes turn by as much as the gaze asks, up to this (degrees).
LOOK_RANGE_DEG = 90.0
# Mesh colours (RGBA) by side: the avatar's left, right and middle.
COLOURS = {"Left": (0.25, 0.55, 0.95, 1.0), "Right": (0.95, 0.6, 0.2, 1.0), "": (0.8, 0.8, 0.82, 1.0)}
#: The glTF node (and mesh) name of the face that build_vrm's `expressions` morph.
FACE_NODE = "Face"
# The VRM 0.x blend shape preset of each VRM 1.0 expression preset; other names are custom expressions.
VRM0_PRESETS = {
    "aa": "a",
    "ih": "i",
    "ou": "u",
    "ee": "e",
    "oh": "o",
    "blink": "blink",
    "blinkLeft": "blink_l",
    "blinkRight": "blink_r",
    "lookUp": "lookup",
    "lookDown": "lookdown",
    "lookLeft": "lookleft",
    "lookRight": "lookright",
    "happy": "joy",
    "angry": "angry",
    "sad": "sorrow",
    "relaxed": "fun",
    "neutral": "neutral",
}
VRM1_PRESETS = (*VRM0_PRESETS, "surprised")
BOX_TRIANGLES = np.array(
    [
        [0, 1, 3],
        [0, 3, 2],
        [4, 6, 7],
        [4, 7, 5],
        [0, 4, 5],
        [0, 5, 1],
        [2, 3, 7],
        [2, 7, 6],
        [0, 2, 6],
        [0, 6, 4],
        [1, 5, 7],
        [1, 7, 3],
    ],
    dtype=np.uint16,
)
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963


def vrm_name(unity: str, version: str) -> str:
    """The bone's name in a VRM file: lowerCamelCase; VRM 1.0 shifts the thumb names (Proximal -> Metacarpal...)."""
    if version == "1.0" and "Thumb" in unity:
        for old, new in (("Proximal", "Metacarpal"), ("Intermediate", "Proximal")):
            if unity.endswith(old):
                unity = unity[: -len(old)] + new
                break
    return unity[0].lower() + unity[1:]


def segment_box(end: np.ndarray, radius: float) -> np.ndarray:
    """The 8 corners (8, 3) of a square box of half-width `radius` from the origin to `end`."""
    along = end / np.linalg.norm(end)
    side = np.cross(along, (0.0, 0.0, 1.0) if abs(along[2]) < 0.9 else (1.0, 0.0, 0.0))
    side /= np.linalg.norm(side)
    other = np.cross(along, side)
    return np.array(
        [t * end + a * radius * side + b * radius * other for t in (0.0, 1.0) for a in (-1.0, 1.0) for b in (-1.0, 1.0)]
    )


class GlbData:
    """The binary chunk of a glTF file being built, with the document's bufferViews and accessors into it."""

    def __init__(self, document: dict[str, Any]) -> None:
        self.document = document
        self.binary = b""
        document.update(bufferViews=[], accessors=[])

    def accessor(self, values: np.ndarray, target: int) -> int:
        """Append float32 VEC3 points (with their min and max, as glTF requires) or uint16 indices; their accessor."""
        data = values.tobytes()
        self.document["bufferViews"].append(
            {"buffer": 0, "byteOffset": len(self.binary), "byteLength": len(data), "target": target}
        )
        self.binary += data + b"\0" * (-len(data) % 4)
        view = len(self.document["bufferViews"]) - 1
        if target == ELEMENT_ARRAY_BUFFER:
            entry = {"bufferView": view, "componentType": 5123, "count": values.size, "type": "SCALAR"}
        else:
            entry = {
                "bufferView": view,
                "componentType": 5126,
                "count": len(values),
                "type": "VEC3",
                "min": values.min(axis=0).tolist(),
                "max": values.max(axis=0).tolist(),
            }
        self.document["accessors"].append(entry)
        return len(self.document["accessors"]) - 1


def add_box_mesh(
    glb: GlbData, nodes: list[dict[str, Any]], parent: int, corners: np.ndarray, material: int, name: str
) -> dict[str, Any]:
    """A box mesh (its 8 `corners`) on a new node `name` below node `parent`; returns the mesh's primitive."""
    points = corners.astype(np.float32)
    primitive = {
        "attributes": {"POSITION": glb.accessor(points, ARRAY_BUFFER)},
        "indices": glb.accessor(BOX_TRIANGLES, ELEMENT_ARRAY_BUFFER),
        "material": material,
    }
    meshes = glb.document["meshes"]
    meshes.append({"primitives": [primitive]})
    nodes[parent]["children"].append(len(nodes))
    nodes.append({"name": name, "mesh": len(meshes) - 1})
    return primitive


def add_face(glb: GlbData, nodes: list[dict[str, Any]], head: int, scale: float, turn: np.ndarray, count: int) -> None:
    """The face: a box in front of the head with `count` morph targets, each moving its front a different way."""
    corners = (segment_box(np.array([0.0, 0.0, 0.03]), 0.05) + (0.0, 0.1, 0.08)) * scale * turn
    primitive = add_box_mesh(glb, nodes, head, corners, list(COLOURS).index(""), FACE_NODE)
    front = np.arange(8) >= 4  # segment_box's corners at the far end
    primitive["targets"] = []
    for k in range(count):
        shift = np.zeros((8, 3), np.float32)
        shift[front] = np.array([0.004 * (k % 3 - 1), -0.01 * (k + 1), 0.01]) * scale * turn
        primitive["targets"].append({"POSITION": glb.accessor(shift, ARRAY_BUFFER)})
    glb.document["meshes"][-1]["weights"] = [0.0] * count


def expressions_extension(version: str, names: tuple[str, ...], face_node: int, face_mesh: int) -> dict[str, Any]:
    """The VRM's expressions, expression k binding the face's morph target k with full weight: VRMC_vrm 1.0
    `expressions` (presets and custom ones, bound by node) or VRM 0.x `blendShapeMaster` (by mesh, weight 0..100)."""
    if version == "1.0":
        blocks: dict[str, dict[str, Any]] = {"preset": {}, "custom": {}}
        for k, name in enumerate(names):
            blocks["preset" if name in VRM1_PRESETS else "custom"][name] = {
                "morphTargetBinds": [{"node": face_node, "index": k, "weight": 1.0}],
                "isBinary": False,
                "overrideBlink": "none",
                "overrideLookAt": "none",
                "overrideMouth": "none",
            }
        return {"expressions": blocks}
    groups = [
        {
            "name": name,
            "presetName": VRM0_PRESETS.get(name, "unknown"),
            "binds": [{"mesh": face_mesh, "index": k, "weight": 100}],
            "isBinary": False,
        }
        for k, name in enumerate(names)
    ]
    return {"blendShapeMaster": {"blendShapeGroups": groups}}


def look_at_extension(version: str, kind: str, head: int) -> dict[str, Any]:
    """A look-at of `kind` ("bone" or "expression") from a point in front of the head (node `head`) whose range
    maps are the identity up to LOOK_RANGE_DEG: VRMC_vrm 1.0 `lookAt` or VRM 0.x `firstPerson`."""
    if version == "1.0":
        identity = {"inputMaxValue": LOOK_RANGE_DEG, "outputScale": LOOK_RANGE_DEG}
        maps = ("rangeMapHorizontalInner", "rangeMapHorizontalOuter", "rangeMapVerticalDown", "rangeMapVerticalUp")
        return {"lookAt": {"type": kind, "offsetFromHeadBone": [0.0, 0.07, 0.06], **dict.fromkeys(maps, identity)}}
    identity = {"curve": [0, 0, 0, 1, 1, 1, 1, 0], "xRange": LOOK_RANGE_DEG, "yRange": LOOK_RANGE_DEG}
    maps = ("lookAtHorizontalInner", "lookAtHorizontalOuter", "lookAtVerticalDown", "lookAtVerticalUp")
    return {
        "firstPerson": {
            "firstPersonBone": head,
            "firstPersonBoneOffset": {"x": 0.0, "y": 0.07, "z": 0.06},
            "lookAtTypeName": "Bone" if kind == "bone" else "BlendShape",
            **dict.fromkeys(maps, identity),
        }
    }


def build_vrm(
    version: str,
    avatar: Avatar = AVATAR,
    node_rotations: dict[str, np.ndarray] | None = None,
    meshes: bool = False,
    expressions: tuple[str, ...] = (),
    look_at: str | None = None,
) -> bytes:
    """A glTF 2.0 binary (.vrm) of `avatar` with the VRMC_vrm 1.0 or the VRM 0.x extension; nodes carry the
    Unity names. `node_rotations` (w, x, y, z) go on the bones' nodes (offsets stay in each parent's frame).
    VRM 0.x models face -Z, so their offsets (and rotations) are the avatar's turned 180 degrees about Y. With
    `meshes`, every bone gets a box to each child (and the head a cube), rigidly attached, so the avatar shows.
    `expressions` (VRM 1.0 names: presets such as aa, blink, or custom ones) adds the FACE_NODE mesh on the
    head, morph target k for expression k, and the expressions binding them. `look_at` ("bone" or "expression")
    adds a look-at of that kind (`look_at_extension`); without it the VRM has none."""
    index = {bone: i for i, (bone, _, _) in enumerate(avatar)}
    turn = np.array([1.0, 1.0, 1.0]) if version == "1.0" else np.array([-1.0, 1.0, -1.0])
    nodes: list[dict[str, Any]] = [
        {
            "name": bone,
            "translation": (np.asarray(offset) * turn).tolist(),
            "children": [index[child] for child, parent, _ in avatar if parent == bone],
        }
        for bone, _, offset in avatar
    ]
    for bone, (w, x, y, z) in (node_rotations or {}).items():
        nodes[index[bone]]["rotation"] = [x, y, z, w] if version == "1.0" else [-x, y, -z, w]
    document: dict[str, Any] = {
        "asset": {"version": "2.0", "generator": "gesturecast tests"},
        "scene": 0,
        "scenes": [{"nodes": [index["Hips"]]}],
        "nodes": nodes,
    }
    glb = None
    if meshes or expressions:
        glb = GlbData(document)
        document.update(
            materials=[
                {
                    "name": name or "Middle",
                    "pbrMetallicRoughness": {
                        "baseColorFactor": list(colour),
                        "metallicFactor": 0.0,
                        "roughnessFactor": 0.8,
                    },
                }
                for name, colour in COLOURS.items()
            ],
            meshes=[],
        )
    scale = float(np.linalg.norm(dict((b, o) for b, _, o in avatar)["Spine"])) / 0.1  # the avatar's size
    if meshes:
        pieces = [(bone, np.asarray(offset) * turn, 0.025 * scale) for child, bone, offset in avatar if bone]
        pieces += [("Head", np.array([0.0, 0.22, 0.0]) * scale, 0.09 * scale)]
        for bone, end, radius in pieces:
            side = next((s for s in ("Left", "Right") if bone.startswith(s)), "")
            name = f"{bone} mesh {len(document['meshes']) + 1}"
            add_box_mesh(glb, nodes, index[bone], segment_box(end, radius), list(COLOURS).index(side), name)
    face: dict[str, Any] = {}
    if expressions:
        add_face(glb, nodes, index["Head"], scale, turn, len(expressions))
        face = expressions_extension(version, expressions, len(nodes) - 1, len(document["meshes"]) - 1)
    if look_at:
        face.update(look_at_extension(version, look_at, index["Head"]))
    if glb:
        document["buffers"] = [{"byteLength": len(glb.binary)}]
    for node in nodes:
        if "children" in node and not node["children"]:
            del node["children"]
    if version == "1.0":
        extension = {
            "VRMC_vrm": {
                "specVersion": "1.0",
                "meta": {
                    "name": "gesturecast test avatar",
                    "version": "1",
                    "authors": ["gesturecast tests"],
                    "licenseUrl": "https://vrm.dev/licenses/1.0/",
                },
                "humanoid": {
                    "humanBones": {vrm_name(bone, version): {"node": i} for i, (bone, _, _) in enumerate(avatar)}
                },
                **face,
            }
        }
    else:
        extension = {
            "VRM": {
                "specVersion": "0.0",
                "meta": {"title": "gesturecast test avatar", "version": "1", "author": "gesturecast tests"},
                "humanoid": {
                    "humanBones": [
                        {"bone": vrm_name(bone, version), "node": i, "useDefaultValues": True}
                        for i, (bone, _, _) in enumerate(avatar)
                    ]
                },
                **face,
            }
        }
    document.update(extensionsUsed=list(extension), extensions=extension)
    payload = json.dumps(document).encode()
    payload += b" " * (-len(payload) % 4)
    chunks = len(payload).to_bytes(4, "little") + b"JSON" + payload
    if glb:
        chunks += len(glb.binary).to_bytes(4, "little") + b"BIN\0" + glb.binary
    return b"glTF" + (2).to_bytes(4, "little") + (12 + len(chunks)).to_bytes(4, "little") + chunks


def baked_pose(avatar: Avatar, rotations: dict[str, np.ndarray]) -> Avatar:
    """`avatar` with a pose baked into its offsets: the same bones, rest positions posed by `rotations`
    (local, w x y z), no node rotations (as exporters write an A-pose)."""
    from gesturecast.model.geometry.rotations import quat_apply, quat_mul

    identity = np.array([1.0, 0.0, 0.0, 0.0])
    world: dict[str | None, np.ndarray] = {None: identity}
    position: dict[str | None, np.ndarray] = {None: np.zeros(3)}
    baked = []
    for bone, parent, offset in avatar:
        position[bone] = position[parent] + quat_apply(world[parent], np.asarray(offset, dtype=float))
        world[bone] = quat_mul(world[parent], rotations.get(bone, identity))
        baked.append((bone, parent, tuple((position[bone] - position[parent]).tolist())))
    return tuple(baked)


def scaled(avatar: Avatar, factor: float) -> Avatar:
    """`avatar` `factor` times as tall."""
    return tuple((bone, parent, tuple(factor * v for v in offset)) for bone, parent, offset in avatar)
