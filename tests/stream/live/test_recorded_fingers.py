"""Procedural fingers in BVH recordings: a model on a ZEGGS-shaped skeleton (which drops the finger joints, as the
ZEGGS configs do) streams real speech through the real `gesturecast stream --record`; the recording's finger joints
carry, frame by frame, the finger rotations the same run sent over raw OSC (decoded by python-osc), and stay at rest
with --no-fingers."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pythonosc.osc_packet import OscPacket

from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.geometry.rotations import quat_inv, quat_mul
from gesturecast.model.nets.checkpoint import save_checkpoint
from gesturecast.stream.tools.bench.inputs import random_checkpoint_content
from gesturecast.stream.tools.bench.zeggs import zeggs_like_skeleton
from gesturecast.stream.wire.frame import FINGER_BONES
from gesturecast.stream.wire.osc_publisher import FINGERS_ADDRESS
from helpers.data import ARCTIC
from helpers.osc import UdpCollector

#: The ZEGGS map's joint of each finger bone (configs/skeletons/zeggs.toml).
ZEGGS_JOINT = {
    f"{side}{finger}{part}": f"{side}Hand{zeggs}{k}"
    for side in ("Left", "Right")
    for finger, zeggs in (
        ("Thumb", "Thumb"),
        ("Index", "Index"),
        ("Middle", "Middle"),
        ("Ring", "Ring"),
        ("Little", "Pinky"),
    )
    for k, part in enumerate(("Proximal", "Intermediate", "Distal"), start=1)
}


@pytest.fixture(scope="module")
def zeggs_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("zeggs") / "zeggs.pt"
    save_checkpoint(path, random_checkpoint_content("small", full_skeleton=zeggs_like_skeleton()))
    return path


def _record(model: Path, out: Path, *flags: str) -> list[bytes]:
    collector = UdpCollector()
    command = [sys.executable, "-m", "gesturecast.stream.cli", "stream", "--model", str(model), "--wav", str(ARCTIC[0])]
    command += ["--fast", "--record", str(out), "--osc", f"127.0.0.1:{collector.port}", *flags]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return collector.wait_for(1 << 30, timeout=1.0)


def _osc_fingers(datagrams: list[bytes]) -> dict[int, np.ndarray]:
    """The finger rotations (30, 4) of every frame index the raw OSC stream carried."""
    chunks: dict[int, list[float]] = {}
    for datagram in datagrams:
        for timed in OscPacket(datagram).messages:
            if timed.message.address == FINGERS_ADDRESS:
                values = list(timed.message.params)
                chunks.setdefault(values[0], []).extend(values[3:])
    return {k: np.array(v).reshape(-1, 4) for k, v in chunks.items() if len(v) == 4 * len(FINGER_BONES)}


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angle (degrees) of the rotation between unit quaternions a and b, well conditioned near zero."""
    relative = quat_mul(quat_inv(a), b)
    return np.degrees(2.0 * np.arctan2(np.linalg.norm(relative[..., 1:], axis=-1), np.abs(relative[..., 0])))


def test_the_recording_carries_the_streamed_fingers(zeggs_model: Path, tmp_path: Path) -> None:
    out = tmp_path / "take.bvh"
    sent = _osc_fingers(_record(zeggs_model, out))
    motion = read_bvh(out)
    joints = [motion.skeleton.names.index(ZEGGS_JOINT[bone]) for bone in FINGER_BONES]
    recorded = motion.rotations[:, joints]  # (T, 30, 4) local rotations
    common = sorted(k for k in sent if k < len(recorded))
    assert len(common) > 0.9 * len(recorded) > 50
    errors = np.stack([_angle_deg(recorded[k], sent[k]) for k in common])
    assert errors.max() < 0.001  # five decimals of Euler degrees, float32 on the wire
    ranges = _angle_deg(recorded, recorded[:1]).max(axis=0)
    assert ranges.max() >= 10.0  # the fingers move, they are not at rest


def test_no_fingers_records_them_at_rest(zeggs_model: Path, tmp_path: Path) -> None:
    out = tmp_path / "take.bvh"
    _record(zeggs_model, out, "--no-fingers")
    motion = read_bvh(out)
    joints = [motion.skeleton.names.index(ZEGGS_JOINT[bone]) for bone in FINGER_BONES]
    np.testing.assert_allclose(np.abs(motion.rotations[:, joints, 0]), 1.0, atol=1e-9)
