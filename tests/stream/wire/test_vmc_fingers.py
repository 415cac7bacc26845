"""Procedural fingers over VMC: a real `gesturecast stream` of the shipped model on real speech, received on a UDP
socket and decoded with python-osc, sends all 30 finger bones every frame, moving, within the datagram limit;
`--no-fingers` sends none; with `--no-face` (these streams) no eye bones go out either (test_vmc_eyes.py)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from pythonosc.osc_packet import OscPacket

from gesturecast.stream.wire.frame import FINGER_BONES
from gesturecast.stream.wire.osc_publisher import MAX_DATAGRAM
from gesturecast.stream.wire.vmc_publisher import EYE_BONES
from helpers.data import ARCTIC
from helpers.osc import UdpCollector


def stream_vmc(*extra: str) -> list[bytes]:
    """The VMC datagrams of `gesturecast stream` of ARCTIC a0007 (shipped model, --fast) with `extra` options."""
    collector = UdpCollector()
    done = subprocess.run(
        [sys.executable, "-m", "gesturecast.stream.cli", "stream", "--wav", str(ARCTIC[0]), "--fast"]
        + ["--vmc", f"127.0.0.1:{collector.port}", "--no-face", *extra],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    return collector.wait_for(10**9, timeout=1.0)


def frames_of(datagrams: list[bytes]) -> list[dict[str, np.ndarray]]:
    """Each frame's Bone/Pos messages, bone name -> its 7 floats; a frame ends with the bundle holding /VMC/Ext/T."""
    frames, bones = [], {}
    for datagram in datagrams:
        for timed in OscPacket(datagram).messages:
            message = timed.message
            if message.address == "/VMC/Ext/Bone/Pos":
                assert isinstance(message.params[0], str) and len(message.params) == 8
                bones[message.params[0]] = np.array(message.params[1:], dtype=np.float64)
            elif message.address == "/VMC/Ext/T":
                frames.append(bones)
                bones = {}
    assert not bones, "bone messages after the last /VMC/Ext/T"
    return frames


@pytest.fixture(scope="module")
def with_fingers() -> list[bytes]:
    return stream_vmc()


def test_all_finger_bones_arrive_every_frame_as_unit_quaternions(with_fingers: list[bytes]) -> None:
    assert max(len(datagram) for datagram in with_fingers) <= MAX_DATAGRAM
    frames = frames_of(with_fingers)
    assert len(frames) >= 110  # 4 s of speech at 30 fps
    for bones in frames:
        assert set(FINGER_BONES) <= set(bones), sorted(set(FINGER_BONES) - set(bones))
        fingers = np.stack([bones[name] for name in FINGER_BONES])
        np.testing.assert_allclose(np.linalg.norm(fingers[:, 3:], axis=1), 1.0, atol=1e-6)
        assert np.linalg.norm(fingers[:, :3], axis=1).min() > 0.01  # rest offsets, never a collapsed hand


def test_no_face_sends_no_eye_bones(with_fingers: list[bytes]) -> None:
    frames = frames_of(with_fingers)
    assert all(not set(EYE_BONES) & set(bones) for bones in frames)
    assert all("Head" in bones for bones in frames)


def test_finger_joints_move_over_the_clip(with_fingers: list[bytes]) -> None:
    """The flexion of the proximal bones (their angle about Unity's Z, which flexes the left hand about +Z and the
    right about -Z) changes over the sentence for every bone, and spans at least 10 degrees in each hand (the little
    finger curls deeper than the index; how far each hand moves in one sentence is the model's choice)."""
    frames = frames_of(with_fingers)
    ranges = {}
    for name in ("LeftIndexProximal", "RightIndexProximal", "LeftLittleProximal", "RightLittleProximal"):
        x, y, z, w = np.stack([bones[name][3:] for bones in frames]).T
        flexion = np.degrees(2.0 * np.arctan2(z if name.startswith("Left") else -z, w))
        assert np.all(flexion > -10.0), (name, flexion.min())  # never bent backwards much
        ranges[name] = flexion.max() - flexion.min()
    assert min(ranges.values()) > 1.0, ranges
    for side in ("Left", "Right"):
        assert max(span for name, span in ranges.items() if name.startswith(side)) >= 10.0, ranges


def test_no_fingers_sends_none() -> None:
    datagrams = stream_vmc("--no-fingers")
    frames = frames_of(datagrams)
    assert len(frames) >= 110
    assert all(not set(FINGER_BONES) & set(bones) for bones in frames)
    assert all("LeftHand" in bones for bones in frames)
