"""The viewer's fingers in the system's headless Chromium, against a live `gesturecast stream` of the shipped model
replaying real speech: the page asks for the fingers, and a dropped VRM (1.0 and 0.x, with all 30 finger bones)
has every normalized finger bone set to the streamed rotation of the frame it shows, while the proximal bones
turn over the sentence (a stream without fingers leaves them at rest: test_viewer_vrm.py); and the skeleton view
places the finger bones by forward kinematics from the hello's finger parents and rest offsets, its finger tips
moving against their hands with the streamed rotations."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from vrm_builder import FINGERED_AVATAR, build_vrm, vrm_name

from gesturecast.model.core.humanoid_bones import TREE_PARENT
from gesturecast.model.geometry.rotations import quat_apply, quat_inv, quat_mul
from gesturecast.stream.wire.frame import FINGER_BONES
from gesturecast.stream.wire.ws_protocol import FINGER_PARENTS, FINGER_REST_OFFSETS
from helpers.browser import Browser, StreamProcess, free_port

SAMPLES = 90  # distinct frames recorded per avatar (3 s of the stream: about one pass of the file)
MIN_TURN_DEGREES = 5.0
PROXIMALS = tuple(name for name in FINGER_BONES if name.endswith("Proximal"))
# VRM 0.x models face -Z: the viewer turns a rotation (x, y, z, w) into (-x, y, -z, w) for them.
VRM0_FLIP = np.array([-1.0, 1.0, -1.0, 1.0])

# Installed in the page once an avatar is loaded: for each new frame the avatar is posed as, its time, its streamed
# finger rotations (w, x, y, z) and the avatar's normalized finger bones (x, y, z, w), in hello.fingers order.
RECORDER = """
(() => {
  const preview = window.__gesturecast.overlays[0];
  const bones = %(bones)s;
  const samples = [];
  let seen = null;
  const timer = setInterval(() => {
    if (preview.frame === seen || preview.frame === null) return;
    seen = preview.frame;
    samples.push({
      time: seen.time,
      streamed: Array.from(seen.fingerRotations),
      avatar: bones.map((name) => preview.normalizedQuaternion(name)),
    });
  }, 5);
  window.__fingerSamples = { samples, stop: () => clearInterval(timer) };
  return true;
})()
"""


# Installed in the page: for each new frame whose fingers the skeleton view drew, that frame's root and humanoid
# rotations, its hand joints' world positions and finger rotations, and the view's hands, finger bones and tips.
SKELETON_RECORDER = """
(() => {
  const view = window.__gesturecast.view;
  const hands = view.fingers.hands.map((hand) => hand.joint);
  const samples = [];
  let seen = null;
  const timer = setInterval(() => {
    if (view.fingerFrame === seen || view.fingerFrame === null) return;
    seen = view.fingerFrame;
    samples.push({
      root: Array.from(seen.rootRotation),
      humanoid: Array.from(seen.humanoidRotations),
      wrists: hands.map((joint) => Array.from(seen.worldPositions.subarray(3 * joint, 3 * joint + 3))),
      fingers: Array.from(seen.fingerRotations),
      hands: view.fingerPose.hands,
      bones: view.fingerPose.poses.map((pose) => pose[0]),
      tips: [...view.fingerPose.tips.entries()],
    });
  }, 5);
  window.__skeletonSamples = { samples, stop: () => clearInterval(timer) };
  return true;
})()
"""
# Run in the page: the skeleton canvas's painted pixels when the latest frame is drawn with its fingers, and without.
PAINTED = """
(() => {
  const view = window.__gesturecast.view;
  const frame = window.__gesturecast.state.frame;
  const canvas = view.context.canvas;
  const painted = () => view.context.getImageData(0, 0, canvas.width, canvas.height).data
    .filter((value, i) => i % 4 === 3 && value).length;
  const plan = view.fingers;
  view.draw(frame);
  const withFingers = painted();
  view.fingers = null;
  view.draw(frame);
  view.fingers = plan;
  return [withFingers, painted()];
})()
"""
MIN_FINGER_PIXELS = 50
MIN_TIP_TRAVEL = 0.005  # metres, against its hand, of each hand's most moving finger tip over the samples


@pytest.fixture(scope="module")
def live(data_dir: Path) -> Iterator[int]:
    """`gesturecast stream --model default --wav arctic_a0007 --loop --ws` (fingers on: the default) on a free
    port; yields the port."""
    port = free_port()
    server = StreamProcess(Path("default"), data_dir / "speech" / "arctic_a0007.wav", port)
    try:
        yield port
    finally:
        server.stop()


def record(browser: Browser) -> list[dict[str, Any]]:
    """SAMPLES samples of the recorder above."""
    browser.js(RECORDER % {"bones": [vrm_name(name, "1.0") for name in FINGER_BONES]})
    browser.wait_for(f"window.__fingerSamples.samples.length >= {SAMPLES}", timeout=SAMPLES / 5 + 20)
    return browser.js("(() => { window.__fingerSamples.stop(); return window.__fingerSamples.samples; })()")


def turn_degrees(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angles (degrees) of the rotations between unit quaternions a and b (..., 4)."""
    dots = np.abs(np.sum(a * b, axis=-1))
    return np.degrees(2.0 * np.arccos(np.clip(dots, 0.0, 1.0)))


def test_viewer_drives_the_avatars_fingers_from_the_stream(live: int, browser: Browser, tmp_path: Path) -> None:
    browser.open(f"http://127.0.0.1:{live}/")
    browser.wait_for("window.__gesturecast && window.__gesturecast.state.frame !== null", timeout=60)
    assert browser.js("window.__gesturecast.state.hello.fingers") == list(FINGER_BONES), "no fingers asked for"
    assert browser.js("window.__gesturecast.state.frame.fingerRotations.length") == 4 * len(FINGER_BONES)
    proximal = [FINGER_BONES.index(name) for name in PROXIMALS]
    for version, label in (("1.0", "VRM 1.0"), ("0.0", "VRM 0.x")):
        path = tmp_path / f"fingers-{version}.vrm"
        path.write_bytes(build_vrm(version, FINGERED_AVATAR, meshes=True))
        browser.call("set_files", selector="#vrm-file", path=str(path))
        status = browser.wait_for(
            f"(t => t.startsWith({path.name + ':'!r}) && t)(document.getElementById('vrm-status').textContent)",
            timeout=30,
        )
        assert label in status, status
        driven = browser.js("window.__gesturecast.overlays[0].targets.filter((t) => t.finger >= 0).length")
        assert driven == len(FINGER_BONES), f"{label}: {driven} finger bones driven"
        samples = record(browser)
        streamed = np.array([s["streamed"] for s in samples]).reshape(len(samples), -1, 4)
        streamed_xyzw = streamed[..., [1, 2, 3, 0]] * (VRM0_FLIP if version == "0.0" else 1.0)
        avatar = np.array([s["avatar"] for s in samples], dtype=float)
        off = turn_degrees(avatar, streamed_xyzw)
        assert off.max() < 0.05, f"{label}: a finger bone is {off.max():.3f} degrees off its streamed rotation"
        turns = turn_degrees(avatar[:, None, proximal], avatar[None, :, proximal]).max(axis=(0, 1))
        assert turns.max() >= MIN_TURN_DEGREES, (
            f"{label}: the proximal bones hardly turn: {dict(zip(PROXIMALS, turns))}"
        )
    assert browser.js("window.__gesturecast.connection.badMessages") == 0
    assert browser.call("page_errors") == []


def expected_fingers(sample: dict[str, Any], humanoid: list[str]) -> tuple[np.ndarray, np.ndarray, dict[int, Any]]:
    """Forward kinematics of one recorded frame, computed here: each hand's world rotation (the root's, then the
    humanoid local rotations from Hips down Unity's tree), every finger bone's world position and rotation from its
    parent's (at FINGER_REST_OFFSETS), and each finger's tip one distal offset beyond its distal bone."""
    rotations = np.array(sample["humanoid"]).reshape(-1, 4)
    fingers = np.array(sample["fingers"]).reshape(-1, 4)
    world: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for hand, wrist in zip(("LeftHand", "RightHand"), sample["wrists"]):
        chain, bone = [], hand
        while bone is not None:
            chain.insert(0, bone)
            bone = TREE_PARENT[bone]
        rotation = np.array(sample["root"])
        for bone in chain:
            if bone in humanoid:
                rotation = quat_mul(rotation, rotations[humanoid.index(bone)])
        world[hand] = (np.array(wrist), rotation)
    tips = {}
    for k, (name, parent) in enumerate(zip(FINGER_BONES, FINGER_PARENTS)):
        position, rotation = world[parent]
        world[name] = (position + quat_apply(rotation, FINGER_REST_OFFSETS[k]), quat_mul(rotation, fingers[k]))
        if name.endswith("Distal"):
            tips[k] = world[name][0] + quat_apply(world[name][1], FINGER_REST_OFFSETS[k])
    hands = np.stack([world[hand][1] for hand in ("LeftHand", "RightHand")])
    return hands, np.stack([world[name][0] for name in FINGER_BONES]), tips


def test_skeleton_view_draws_the_fingers_from_the_stream(live: int, browser: Browser) -> None:
    """The hello gives every finger bone's parent and rest offset; the skeleton view paints the fingers (at least
    MIN_FINGER_PIXELS more than without them) and poses each finger bone where
    forward kinematics (computed here) puts it, for SAMPLES frames it drew; and in each hand's own frame some finger
    tip travels at least MIN_TIP_TRAVEL over them."""
    browser.open(f"http://127.0.0.1:{live}/")
    browser.wait_for("window.__gesturecast && window.__gesturecast.state.frame !== null", timeout=60)
    hello = browser.js("window.__gesturecast.state.hello")
    assert hello["fingerParents"] == list(FINGER_PARENTS)
    np.testing.assert_allclose(hello["fingerRestOffsets"], FINGER_REST_OFFSETS, atol=1e-6)
    assert browser.js("window.__gesturecast.view.fingers.hands.every((hand) => hand.joint >= 0)"), "a hand is unplaced"
    with_fingers, without = browser.js(PAINTED)
    assert with_fingers >= without + MIN_FINGER_PIXELS, f"the fingers paint {with_fingers - without} pixels"
    browser.js(SKELETON_RECORDER)
    browser.wait_for(f"window.__skeletonSamples.samples.length >= {SAMPLES}", timeout=SAMPLES / 5 + 20)
    samples = browser.js("(() => { window.__skeletonSamples.stop(); return window.__skeletonSamples.samples; })()")
    local_tips = []
    for sample in samples:
        hands, bones, tips = expected_fingers(sample, hello["humanoidBones"])
        np.testing.assert_allclose([hand[1] for hand in sample["hands"]], hands, atol=1e-6)
        np.testing.assert_allclose(sample["bones"], bones, atol=1e-6)
        assert sorted(k for k, _ in sample["tips"]) == sorted(tips)
        for k, tip in sample["tips"]:
            np.testing.assert_allclose(tip, tips[k], atol=1e-6)
        side = {k: int(FINGER_BONES[k].startswith("Right")) for k in tips}
        local_tips.append(
            [
                quat_apply(quat_inv(hands[side[k]]), np.array(tip) - sample["wrists"][side[k]])
                for k, tip in sample["tips"]
            ]
        )
    travel = np.ptp(np.array(local_tips), axis=0).max(axis=-1)  # per tip, its largest range along an axis
    tip_names = [FINGER_BONES[k] for k, _ in samples[0]["tips"]]
    for side in ("Left", "Right"):
        moved = max(t for t, name in zip(travel, tip_names) if name.startswith(side))
        assert moved >= MIN_TIP_TRAVEL, f"{side} finger tips hardly move: {dict(zip(tip_names, travel.round(4)))}"
    assert browser.js("window.__gesturecast.connection.badMessages") == 0
    assert browser.call("page_errors") == []
