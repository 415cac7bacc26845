"""The viewer's VRM preview in the system's headless Chromium: small humanoid avatars (made here as .vrm files,
VRM 0.x and 1.0, in a T-pose or an A-pose, one tall) in a known pose, whose bones must follow the streamed
humanoid rotations and skeleton, framed in view; and the vendored three-vrm bundle the preview loads."""

from __future__ import annotations

import os
import shutil
import threading
from pathlib import Path
from typing import Any

import numpy as np
from vrm_builder import AVATAR, baked_pose, build_vrm, scaled, vrm_name

from helpers.browser import Browser

REPO = Path(__file__).resolve().parents[2]
# Screenshots of the test's avatars for the docs: written when missing or with GESTURECAST_UPDATE_SCREENSHOT=1.
SCREENSHOTS = {
    "apose-vrm1": REPO / "docs" / "screenshot-vrm-apose.png",
    "tall-apose-vrm1": REPO / "docs" / "screenshot-vrm-tall.png",
}

# ---------------------------------------------------------------- the VRM preview, on a known pose

# The known pose: local rotations (axis, degrees) of some bones, the rest at identity, and the root.
POSE = {
    "Spine": ((1, 0, 0), 12.0),
    "LeftShoulder": ((0, 0, 1), 15.0),
    "LeftUpperArm": ((0.3, 0.2, -0.9), 60.0),
    "LeftLowerArm": ((0, 1, 0.2), 70.0),
    "LeftThumbIntermediate": ((0, 0.4, 1), 40.0),
    "RightUpperArm": ((0.1, -0.5, 1), 50.0),
    "Head": ((0.2, 1, 0), -25.0),
    "LeftUpperLeg": ((1, 0, 0), -30.0),
}
ROOT_YAW_DEGREES = 30.0
ROOT_POSITION = (0.4, 0.0, -0.3)
CHECKED_BONES = (
    "LeftUpperArm",
    "LeftLowerArm",
    "LeftThumbIntermediate",
    "RightUpperArm",
    "Head",
    "LeftUpperLeg",
    "Spine",
)


def axis_angle(axis: tuple[float, ...], degrees: float) -> np.ndarray:
    """A unit quaternion (w, x, y, z)."""
    from gesturecast.model.geometry.rotations import quat_from_axis_angle

    direction = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.asarray(quat_from_axis_angle(direction, np.radians(degrees)), dtype=float)


# Arms 45 degrees down from the T-pose, legs a little apart: an A-pose.
A_POSE = {
    "LeftUpperArm": ((0, 0, 1), -45.0),
    "RightUpperArm": ((0, 0, 1), 45.0),
    "LeftUpperLeg": ((0, 0, 1), 6.0),
    "RightUpperLeg": ((0, 0, 1), -6.0),
}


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
    info = StreamInfo(
        names, parents, np.array([offset for _, _, offset in AVATAR]), 30.0, styles=("test",), humanoid_bones=names
    )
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
        # A stream without a face (as `--no-face`): the viewer asked for one, gets GCF1 frames, shows no readout.
        assert browser.js("window.__gesturecast.state.hello.face") == []
        assert browser.js("document.getElementById('face').hidden") is True
        for version, label in (("1.0", "VRM 1.0"), ("0.0", "VRM 0.x")):
            path = tmp_path / f"avatar-{version}.vrm"
            path.write_bytes(build_vrm(version))
            browser.call("set_files", selector="#vrm-file", path=str(path))
            status = browser.wait_for(
                f"(t => t.startsWith({path.name + ':'!r}) && t)(document.getElementById('vrm-status').textContent)",
                timeout=30,
            )
            assert label in status and f"{len(AVATAR)} bones driven" in status, status
            browser.wait_for(
                "window.__gesturecast.overlays.length === 1 && window.__gesturecast.overlays[0].framesApplied > 3",
                timeout=10,
            )
            for bone in CHECKED_BONES:
                page = browser.js(f"window.__gesturecast.overlays[0].normalizedQuaternion({vrm_name(bone, '1.0')!r})")
                streamed = rotations[bone] * (np.array([1.0, -1.0, 1.0, -1.0]) if version == "0.0" else 1.0)
                assert same_rotation(page, streamed), (version, bone, page, rotations[bone])
            for bone in (*(b for b in CHECKED_BONES if b in children), "Hips"):
                child = children[bone]
                start, end = (
                    np.array(browser.js(f"window.__gesturecast.overlays[0].nodeWorldPosition({name!r})"))
                    for name in (bone, child)
                )
                np.testing.assert_allclose(
                    end - start,
                    expected[child] - expected[bone],
                    atol=2e-5,
                    err_msg=f"{version}: {bone}->{child} points the wrong way",
                )
                np.testing.assert_allclose(start, expected[bone], atol=2e-5, err_msg=f"{version}: {bone} misplaced")
            drawn = browser.js(
                "(() => { const g = window.__gesturecast, stage = document.getElementById('stage');"
                " const p = g.overlays[0].nodeWorldPosition('LeftHand');"
                " return [g.overlays[0].screenPosition('LeftHand'),"
                " g.camera.view(stage.clientWidth, stage.clientHeight).project(p).slice(0, 2)]; })()"
            )
            np.testing.assert_allclose(drawn[0], drawn[1], atol=0.5, err_msg="avatar and skeleton views disagree")
        assert browser.js("window.__gesturecast.connection.badMessages") == 0
        assert browser.call("page_errors") == []


def angle_degrees(a: np.ndarray, b: np.ndarray) -> float:
    """The angle between two directions, in degrees."""
    cosine = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))


# Bones whose direction (bone -> child) must follow the stream, whatever the avatar's rest pose.
LIMBS = (
    ("Spine", "Chest"),
    ("UpperChest", "Neck"),
    ("Neck", "Head"),
    *(
        (f"{side}{bone}", f"{side}{child}")
        for side in ("Left", "Right")
        for bone, child in (
            ("Shoulder", "UpperArm"),
            ("UpperArm", "LowerArm"),
            ("LowerArm", "Hand"),
            ("UpperLeg", "LowerLeg"),
            ("LowerLeg", "Foot"),
        )
    ),
)


def test_vrm_preview_follows_the_stream_from_any_rest_pose_and_frames_the_avatar(
    browser: Browser, tmp_path: Path
) -> None:
    """T-pose VRM 0.x and 1.0 avatars, A-pose ones (baked into the offsets, or as node rotations) and a tall one:
    every arm and leg bone points where the streamed skeleton's does (within 5 degrees), and loading an avatar
    frames it, so the tall one is wholly in view."""
    from gesturecast.stream.live.session import packaged_viewer
    from gesturecast.stream.wire.ws_server import WebSocketServer

    info, frame, rotations = known_pose_stream()
    expected = expected_world(rotations, frame.root_rotation)
    a_pose = {bone: axis_angle(*turn) for bone, turn in A_POSE.items()}
    cases = (
        ("tpose-vrm0", "VRM 0.x", build_vrm("0.0", meshes=True)),
        ("tpose-vrm1", "VRM 1.0", build_vrm("1.0", meshes=True)),
        ("apose-vrm1", "VRM 1.0", build_vrm("1.0", baked_pose(AVATAR, a_pose), meshes=True)),
        ("apose-vrm0-rotations", "VRM 0.x", build_vrm("0.0", node_rotations=a_pose, meshes=True)),
        ("tall-apose-vrm1", "VRM 1.0", build_vrm("1.0", scaled(baked_pose(AVATAR, a_pose), 1.45), meshes=True)),
    )
    with WebSocketServer("127.0.0.1", 0, info=info, static_dir=packaged_viewer()) as server, Publishing(server, frame):
        browser.open(f"http://127.0.0.1:{server.port}/")
        browser.wait_for("window.__gesturecast && window.__gesturecast.state.frame !== null", timeout=20)
        for name, label, data in cases:
            path = tmp_path / f"{name}.vrm"
            path.write_bytes(data)
            browser.call("set_files", selector="#vrm-file", path=str(path))
            status = browser.wait_for(
                f"(t => t.startsWith({path.name + ':'!r}) && t)(document.getElementById('vrm-status').textContent)",
                timeout=30,
            )
            assert label in status and f"{len(AVATAR)} bones driven" in status, status
            browser.wait_for(
                "window.__gesturecast.overlays.length === 1 && window.__gesturecast.overlays[0].framesApplied > 3",
                timeout=10,
            )
            for bone, child in LIMBS:
                start, end = (
                    np.array(browser.js(f"window.__gesturecast.overlays[0].nodeWorldPosition({n!r})"))
                    for n in (bone, child)
                )
                off = angle_degrees(end - start, expected[child] - expected[bone])
                assert off < 5.0, f"{name}: {bone}->{child} is {off:.1f} degrees off the stream"
            assert ("calibrated" in status) == ("apose" in name), status  # an A-pose is reported, a T-pose is not
            box, size = browser.js(
                "[window.__gesturecast.overlays[0].boxOnScreen(),"
                " [document.getElementById('stage').clientWidth,"
                " document.getElementById('stage').clientHeight]]"
            )
            assert box["left"] >= 0 and box["top"] >= 0 and box["right"] <= size[0] and box["bottom"] <= size[1], (
                f"{name}: the avatar ({box}) is not wholly in the {size} view"
            )
            assert box["bottom"] - box["top"] > 0.4 * size[1], f"{name}: framed too far away ({box}, view {size})"
            shot = browser.call("screenshot", path=str(tmp_path / f"{name}.png"))
            target = SCREENSHOTS.get(name)
            if target and (not target.exists() or os.environ.get("GESTURECAST_UPDATE_SCREENSHOT") == "1"):
                shutil.copyfile(shot, target)
        assert browser.call("page_errors") == []
