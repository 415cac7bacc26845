"""The viewer's VRM preview in the system's headless Chromium: a small humanoid avatar in a known pose, whose
bones must follow the streamed humanoid rotations, and the vendored three-vrm bundle it loads."""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any

import numpy as np
from helpers.browser import Browser


# ---------------------------------------------------------------- the VRM preview, on a known pose

# A small humanoid in the T-pose of VRM 1.0 (character faces +Z, its left on +X), metres: bone, parent, offset.
AVATAR: tuple[tuple[str, str | None, tuple[float, float, float]], ...] = (
    ("Hips", None, (0.0, 0.95, 0.0)), ("Spine", "Hips", (0.0, 0.1, 0.0)), ("Chest", "Spine", (0.0, 0.12, 0.0)),
    ("UpperChest", "Chest", (0.0, 0.12, 0.0)), ("Neck", "UpperChest", (0.0, 0.12, 0.0)),
    ("Head", "Neck", (0.0, 0.1, 0.0)),
    *((f"{side}{name}", f"{side}{parent}" if parent != "UpperChest" else parent, (sign * x, y, z))
      for side, sign in (("Left", 1.0), ("Right", -1.0))
      for name, parent, (x, y, z) in (
          ("Shoulder", "UpperChest", (0.04, 0.08, 0.0)), ("UpperArm", "Shoulder", (0.1, 0.0, 0.0)),
          ("LowerArm", "UpperArm", (0.26, 0.0, 0.0)), ("Hand", "LowerArm", (0.24, 0.0, 0.0)),
          ("ThumbProximal", "Hand", (0.02, 0.0, 0.02)), ("ThumbIntermediate", "ThumbProximal", (0.03, 0.0, 0.01)),
          ("ThumbDistal", "ThumbIntermediate", (0.025, 0.0, 0.0)))),
    *((f"{side}{name}", f"{side}{parent}" if parent != "Hips" else parent, (sign * x, y, z))
      for side, sign in (("Left", 1.0), ("Right", -1.0))
      for name, parent, (x, y, z) in (
          ("UpperLeg", "Hips", (0.09, -0.05, 0.0)), ("LowerLeg", "UpperLeg", (0.0, -0.42, 0.0)),
          ("Foot", "LowerLeg", (0.0, -0.42, 0.0)), ("Toes", "Foot", (0.0, -0.05, 0.12)))),
)
# The known pose: local rotations (axis, degrees) of some bones, the rest at identity, and the root.
POSE = {"Spine": ((1, 0, 0), 12.0), "LeftShoulder": ((0, 0, 1), 15.0), "LeftUpperArm": ((0.3, 0.2, -0.9), 60.0),
        "LeftLowerArm": ((0, 1, 0.2), 70.0), "LeftThumbIntermediate": ((0, 0.4, 1), 40.0),
        "RightUpperArm": ((0.1, -0.5, 1), 50.0), "Head": ((0.2, 1, 0), -25.0), "LeftUpperLeg": ((1, 0, 0), -30.0)}
ROOT_YAW_DEGREES = 30.0
ROOT_POSITION = (0.4, 0.0, -0.3)
CHECKED_BONES = ("LeftUpperArm", "LeftLowerArm", "LeftThumbIntermediate", "RightUpperArm", "Head", "LeftUpperLeg",
                 "Spine")


def axis_angle(axis: tuple[float, ...], degrees: float) -> np.ndarray:
    """A unit quaternion (w, x, y, z)."""
    from gesturecast.model.geometry.rotations import quat_from_axis_angle

    direction = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.asarray(quat_from_axis_angle(direction, np.radians(degrees)), dtype=float)


def vrm_name(unity: str, version: str) -> str:
    """The bone's name in a VRM file: lowerCamelCase; VRM 1.0 shifts the thumb names (Proximal -> Metacarpal...)."""
    if version == "1.0" and "Thumb" in unity:
        for old, new in (("Proximal", "Metacarpal"), ("Intermediate", "Proximal")):
            if unity.endswith(old):
                unity = unity[: -len(old)] + new
                break
    return unity[0].lower() + unity[1:]


def build_vrm(version: str) -> bytes:
    """A skeleton-only glTF 2.0 binary (.vrm) of AVATAR with the VRMC_vrm 1.0 or the VRM 0.x extension.
    VRM 0.x models face -Z, so their offsets are AVATAR's turned 180 degrees about Y. Nodes carry the Unity names."""
    index = {bone: i for i, (bone, _, _) in enumerate(AVATAR)}
    turn = np.array([1.0, 1.0, 1.0]) if version == "1.0" else np.array([-1.0, 1.0, -1.0])
    nodes = [{"name": bone, "translation": (np.asarray(offset) * turn).tolist(),
              "children": [index[child] for child, parent, _ in AVATAR if parent == bone]}
             for bone, _, offset in AVATAR]
    for node in nodes:
        if not node["children"]:
            del node["children"]
    if version == "1.0":
        extension = {"VRMC_vrm": {
            "specVersion": "1.0",
            "meta": {"name": "gesturecast test avatar", "version": "1", "authors": ["gesturecast tests"],
                     "licenseUrl": "https://vrm.dev/licenses/1.0/"},
            "humanoid": {"humanBones": {vrm_name(bone, version): {"node": i} for i, (bone, _, _) in enumerate(AVATAR)}},
        }}
    else:
        extension = {"VRM": {
            "specVersion": "0.0",
            "meta": {"title": "gesturecast test avatar", "version": "1", "author": "gesturecast tests"},
            "humanoid": {"humanBones": [{"bone": vrm_name(bone, version), "node": i, "useDefaultValues": True}
                                        for i, (bone, _, _) in enumerate(AVATAR)]},
        }}
    document = {"asset": {"version": "2.0", "generator": "gesturecast tests"}, "scene": 0,
                "scenes": [{"nodes": [index["Hips"]]}], "nodes": nodes,
                "extensionsUsed": list(extension), "extensions": extension}
    payload = json.dumps(document).encode()
    payload += b" " * (-len(payload) % 4)
    chunk = len(payload).to_bytes(4, "little") + b"JSON" + payload
    return b"glTF" + (2).to_bytes(4, "little") + (12 + len(chunk)).to_bytes(4, "little") + chunk


def expected_world(bone_rotations: dict[str, np.ndarray], root: np.ndarray) -> dict[str, np.ndarray]:
    """World positions of AVATAR's bones in the known pose (humanoid FK, root rotation and position applied)."""
    from gesturecast.model.geometry.rotations import quat_apply, quat_mul

    rotation: dict[str | None, np.ndarray] = {None: root}
    position: dict[str | None, np.ndarray] = {None: np.asarray(ROOT_POSITION, dtype=float)}
    for bone, parent, offset in AVATAR:
        position[bone] = position[parent] + quat_apply(rotation[parent], np.asarray(offset, dtype=float))
        rotation[bone] = quat_mul(rotation[parent], bone_rotations[bone])
    return {bone: value for bone, value in position.items() if bone is not None}


class Publishing:
    """Publish one frame at 30 fps from a thread while a `with` block runs."""

    def __init__(self, server: Any, frame: Any) -> None:
        self.server, self.frame = server, frame
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.frame.index += 1
            self.frame.time = self.frame.index / 30.0
            self.server.publish(self.frame)
            self._stop.wait(1 / 30)

    def __enter__(self) -> Publishing:
        self._thread.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self._stop.set()
        self._thread.join()


def test_vendored_three_vrm_bundle_is_packaged_and_small() -> None:
    from gesturecast.stream.live.session import packaged_viewer

    bundle = packaged_viewer() / "vendor" / "three-vrm.js"
    assert bundle.is_file() and bundle.stat().st_size < 2 * 1024 * 1024, bundle
    head = bundle.read_text(encoding="utf-8")[:300]
    assert "clients/web-build" in head  # names the command that regenerates it


def known_pose_stream() -> tuple[Any, Any, dict[str, np.ndarray]]:
    """The StreamInfo of AVATAR as the source skeleton, a frame in the known pose, and the bone rotations."""
    from gesturecast.stream.wire.frame import StreamInfo, allocate_frame

    names = tuple(bone for bone, _, _ in AVATAR)
    parents = tuple(names.index(parent) if parent else -1 for _, parent, _ in AVATAR)
    info = StreamInfo(names, parents, np.array([offset for _, _, offset in AVATAR]), 30.0, styles=("test",),
                      humanoid_bones=names)
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    rotations = {bone: axis_angle(*POSE[bone]) if bone in POSE else identity for bone in names}
    root = axis_angle((0, 1, 0), ROOT_YAW_DEGREES)
    frame = allocate_frame(info)
    frame.root_position[:] = ROOT_POSITION
    frame.root_rotation[:] = root
    frame.humanoid_rotations[:] = np.stack([rotations[bone] for bone in names])
    frame.local_rotations[:] = frame.humanoid_rotations
    world = expected_world(rotations, root)
    frame.world_positions[:] = np.stack([world[bone] for bone in names])
    frame.style = "test"
    return info, frame, rotations


def same_rotation(xyzw: list[float], wxyz: np.ndarray) -> bool:
    """True when two unit quaternions (x, y, z, w) and (w, x, y, z) are the same rotation (float32 accuracy)."""
    other = np.array([wxyz[1], wxyz[2], wxyz[3], wxyz[0]])
    return abs(abs(float(np.dot(np.asarray(xyzw), other))) - 1.0) < 1e-5


def test_vrm_preview_follows_the_humanoid_rotations(browser: Browser, tmp_path: Path) -> None:
    from gesturecast.stream.live.session import packaged_viewer
    from gesturecast.stream.wire.ws_server import WebSocketServer

    info, frame, rotations = known_pose_stream()
    expected = expected_world(rotations, frame.root_rotation)
    children = {parent: bone for bone, parent, _ in AVATAR}  # one child per bone is enough for directions
    with WebSocketServer("127.0.0.1", 0, info=info, static_dir=packaged_viewer()) as server, Publishing(server, frame):
        browser.open(f"http://127.0.0.1:{server.port}/")
        browser.wait_for("window.__gesturecast && window.__gesturecast.state.frame !== null", timeout=20)
        for version, label in (("1.0", "VRM 1.0"), ("0.0", "VRM 0.x")):
            path = tmp_path / f"avatar-{version}.vrm"
            path.write_bytes(build_vrm(version))
            browser.call("set_files", selector="#vrm-file", path=str(path))
            status = browser.wait_for(f"(t => t.startsWith({path.name + ':'!r}) && t)"
                                      "(document.getElementById('vrm-status').textContent)", timeout=30)
            assert label in status and f"{len(AVATAR)} bones driven" in status, status
            browser.wait_for("window.__gesturecast.overlays.length === 1 && "
                             "window.__gesturecast.overlays[0].framesApplied > 3", timeout=10)
            for bone in CHECKED_BONES:
                page = browser.js(f"window.__gesturecast.overlays[0].normalizedQuaternion({vrm_name(bone, '1.0')!r})")
                streamed = rotations[bone] * (np.array([1.0, -1.0, 1.0, -1.0]) if version == "0.0" else 1.0)
                assert same_rotation(page, streamed), (version, bone, page, rotations[bone])
            for bone in (*(b for b in CHECKED_BONES if b in children), "Hips"):
                child = children[bone]
                start, end = (np.array(browser.js(f"window.__gesturecast.overlays[0].nodeWorldPosition({name!r})"))
                              for name in (bone, child))
                np.testing.assert_allclose(end - start, expected[child] - expected[bone], atol=2e-5,
                                           err_msg=f"{version}: {bone}->{child} points the wrong way")
                np.testing.assert_allclose(start, expected[bone], atol=2e-5, err_msg=f"{version}: {bone} misplaced")
            drawn = browser.js("(() => { const g = window.__gesturecast, stage = document.getElementById('stage');"
                               " const p = g.overlays[0].nodeWorldPosition('LeftHand');"
                               " return [g.overlays[0].screenPosition('LeftHand'),"
                               " g.camera.view(stage.clientWidth, stage.clientHeight).project(p).slice(0, 2)]; })()")
            np.testing.assert_allclose(drawn[0], drawn[1], atol=0.5, err_msg="avatar and skeleton views disagree")
        assert browser.call("page_errors") == []
