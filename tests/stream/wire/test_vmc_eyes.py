"""The eye bones over VMC: a real `gesturecast stream` of the shipped model on real speech, its gaze held to one side
(--gaze) and then moved to the other by a real OSC control, sends LeftEye and RightEye in the face's bundle every
frame as unit quaternions, turned as far and the same way as the frame's look expressions say, within the datagram
limit (`--no-face` sends none: test_vmc_fingers.py)."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from pythonosc.osc_message_builder import OscMessageBuilder
from pythonosc.osc_packet import OscPacket

from gesturecast.model.features.eyes import FULL_LOOK_DEG
from gesturecast.stream.wire.osc_publisher import MAX_DATAGRAM
from gesturecast.stream.wire.vmc_publisher import EYE_BONES, LOOK_DEG
from helpers.data import ARCTIC
from helpers.osc import UdpCollector

GAZE = (0.8, 0.4)  # held from the start; the control then sends its opposite
MIN_RANGE_DEG = 3.0
LOOKS = ("LookLeft", "LookRight", "LookUp", "LookDown")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def gaze_message(x: float, y: float) -> bytes:
    """/gesturecast/gaze x y, built by python-osc."""
    builder = OscMessageBuilder("/gesturecast/gaze")
    builder.add_arg(x, "f")
    builder.add_arg(y, "f")
    return builder.build().dgram


def eye_frames(datagrams: list[bytes]) -> list[dict[str, list]]:
    """Per frame (ended by the bundle holding /VMC/Ext/T): each eye bone's 7 floats, each look expression's value,
    and the sizes of the datagrams that carried the eyes."""
    frames, current = [], {}
    for datagram in datagrams:
        for timed in OscPacket(datagram).messages:
            message = timed.message
            if message.address == "/VMC/Ext/Bone/Pos" and message.params[0] in EYE_BONES:
                assert len(message.params) == 8 and all(isinstance(v, float) for v in message.params[1:])
                current[message.params[0]] = message.params[1:]
                current.setdefault("sizes", []).append(len(datagram))
            elif message.address == "/VMC/Ext/Blend/Val" and message.params[0] in LOOKS:
                current[message.params[0]] = message.params[1]
            elif message.address == "/VMC/Ext/T":
                frames.append(current)
                current = {}
    return frames


@pytest.fixture(scope="module")
def frames() -> list[dict[str, list]]:
    """The eye frames of a real-time stream of ARCTIC a0007 whose gaze control moves from GAZE to its opposite
    about a second after the first frame arrives."""
    collector, control = UdpCollector(), free_udp_port()
    process = subprocess.Popen(
        [sys.executable, "-m", "gesturecast.stream.cli", "stream", "--wav", str(ARCTIC[0])]
        + ["--vmc", f"127.0.0.1:{collector.port}", f"--gaze={GAZE[0]},{GAZE[1]}", "--control-osc", str(control)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not collector.datagrams and process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(1.0)
        collector.socket.sendto(gaze_message(-GAZE[0], -GAZE[1]), ("127.0.0.1", control))
        _, errors = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 0, errors
    return eye_frames(collector.wait_for(10**9, timeout=1.0))


def gaze_angles(quaternions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Yaw towards the avatar's own left and pitch up (degrees) of where Unity quaternions (x, y, z, w) turn the
    eye's forward axis (+Z; the avatar's left is Unity's -X)."""
    x, y, z, w = quaternions.T
    forward = np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=-1)
    return np.degrees(np.arctan2(-forward[:, 0], forward[:, 2])), np.degrees(np.arcsin(forward[:, 1]))


def test_the_wire_reads_the_look_expressions_with_the_eye_models_angle() -> None:
    assert LOOK_DEG == FULL_LOOK_DEG


def test_both_eyes_arrive_every_frame_in_the_face_bundle(frames: list[dict[str, list]]) -> None:
    assert len(frames) >= 110  # 4 s of speech at 30 fps
    for frame in frames:
        assert set(EYE_BONES) <= set(frame) and set(LOOKS) <= set(frame), sorted(frame)
        assert max(frame["sizes"]) <= MAX_DATAGRAM
        for name in EYE_BONES:
            pose = np.array(frame[name])
            assert abs(np.linalg.norm(pose[3:]) - 1.0) < 1e-6
            assert 0.03 < np.linalg.norm(pose[:3]) < 0.2  # a rest offset from the head, never a collapsed eye


def test_the_eyes_turn_as_the_look_expressions_say(frames: list[dict[str, list]]) -> None:
    """Per frame, yaw = FULL_LOOK_DEG (LookLeft - LookRight) and pitch = FULL_LOOK_DEG (LookUp - LookDown); over
    the run both turn by more than MIN_RANGE_DEG, first to the avatar's left and up, then to its right and down."""
    for name in EYE_BONES:
        yaw, pitch = gaze_angles(np.array([frame[name][3:] for frame in frames]))
        looks = {look: np.array([frame[look] for frame in frames]) for look in LOOKS}
        np.testing.assert_allclose(yaw, FULL_LOOK_DEG * (looks["LookLeft"] - looks["LookRight"]), atol=0.01)
        np.testing.assert_allclose(pitch, FULL_LOOK_DEG * (looks["LookUp"] - looks["LookDown"]), atol=0.01)
        assert np.ptp(yaw) >= MIN_RANGE_DEG and np.ptp(pitch) >= MIN_RANGE_DEG, (name, np.ptp(yaw), np.ptp(pitch))
        assert yaw[0] > 0.5 * FULL_LOOK_DEG * GAZE[0] and pitch[0] > 0.5 * FULL_LOOK_DEG * GAZE[1]
        assert yaw[-1] < -0.5 * FULL_LOOK_DEG * GAZE[0] and pitch[-1] < -0.5 * FULL_LOOK_DEG * GAZE[1]
