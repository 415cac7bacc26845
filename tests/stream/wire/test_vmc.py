"""VMC publisher: Unity coordinate conversion, and real datagrams checked by npm `osc` and python-osc."""

from __future__ import annotations

import numpy as np
import pytest
from pythonosc.osc_packet import OscPacket

from gesturecast.model.core.humanoid_bones import HUMAN_BODY_BONES, is_finger_bone
from gesturecast.stream.wire.frame import StreamInfo
from gesturecast.stream.wire.osc_publisher import MAX_DATAGRAM
from gesturecast.stream.wire.unity import to_unity_positions, to_unity_quaternions
from gesturecast.stream.wire.vmc_publisher import VmcPublisher, pose_rows
from helpers.osc import UdpCollector, decode_with_node, node_args, publish_paced, synthetic_frames, synthetic_info

FRAMES = 300


def rotate(quaternion_xyzw: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """v' = q v q* with the Hamilton product; Unity's Quaternion * Vector3 is this same formula."""
    xyz, w = quaternion_xyzw[:3], quaternion_xyzw[3]
    return vector + 2.0 * np.cross(xyz, np.cross(xyz, vector) + w * vector)


def unity_euler_y(degrees: float) -> np.ndarray:
    """Unity's Quaternion.Euler(0, degrees, 0) as x, y, z, w (a yaw; positive turns +Z toward +X)."""
    half = np.radians(degrees) / 2
    return np.array([0.0, np.sin(half), 0.0, np.cos(half)])


def test_quarter_turn_about_y_becomes_unity_minus_90_yaw() -> None:
    # Source (right-handed, Y-up): +90 deg about +Y, w,x,y,z = (cos 45, 0, sin 45, 0), turns +Z (forward) to +X.
    # Unity mirrors X (left-handed), so that same physical motion turns Unity's +Z to Unity -X: in Unity a
    # positive yaw turns +Z to +X, so the expected rotation is Quaternion.Euler(0, -90, 0) = (0, -sin 45, 0, cos 45).
    source = np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0])
    converted = to_unity_quaternions(source)
    np.testing.assert_allclose(converted, unity_euler_y(-90.0), atol=1e-12)
    np.testing.assert_allclose(rotate(converted, np.array([0.0, 0.0, 1.0])), [-1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(to_unity_positions(np.array([1.0, 0.0, 0.0])), [-1.0, 0.0, 0.0])


def test_conversion_commutes_with_rotating_any_vector() -> None:
    rng = np.random.default_rng(4)
    for _ in range(50):
        quaternion = rng.normal(size=4)
        quaternion /= np.linalg.norm(quaternion)
        vector = rng.normal(size=3)
        w, x, y, z = quaternion
        rotated_in_source = rotate(np.array([x, y, z, w]), vector)
        rotated_in_unity = rotate(to_unity_quaternions(quaternion), to_unity_positions(vector))
        np.testing.assert_allclose(rotated_in_unity, to_unity_positions(rotated_in_source), atol=1e-12)


def full_humanoid_info() -> StreamInfo:
    """A stream driving all 55 HumanBodyBones (fingers included)."""
    info = synthetic_info(30, 0)
    return StreamInfo(info.joint_names, info.parents, info.rest_offsets, info.fps, humanoid_bones=HUMAN_BODY_BONES)


def split_frames(bundles: list[dict]) -> list[list[dict]]:
    """Group consecutive decoded bundles into frames: a frame ends with the bundle that holds /VMC/Ext/T."""
    frames, current = [], []
    for bundle in bundles:
        current.append(bundle)
        if any(packet["address"] == "/VMC/Ext/T" for packet in bundle["packets"]):
            frames.append(current)
            current = []
    assert not current, "bundles after the last /VMC/Ext/T"
    return frames


@pytest.mark.parametrize("info", [synthetic_info(30, 24), full_humanoid_info()], ids=["24-bones", "55-bones"])
def test_vmc_bundles_decoded_by_npm_osc(info: StreamInfo) -> None:
    def send(port: int) -> int:
        publisher = VmcPublisher("127.0.0.1", port, info)
        publish_paced(publisher, synthetic_frames(info, FRAMES))
        publisher.close()
        assert publisher.stats.send_errors == 0
        return publisher.stats.datagrams

    lines = decode_with_node(send)
    assert all("error" not in line for line in lines)
    assert max(line["size"] for line in lines) <= MAX_DATAGRAM
    assert all("packets" in line["packet"] for line in lines)  # every datagram is a bundle
    frames = split_frames([line["packet"] for line in lines])
    assert len(frames) == FRAMES
    times = []
    for frame, expected in zip(frames, synthetic_frames(info, FRAMES)):
        seen: list[str] = []
        for bundle in frame:
            kinds = set()
            for packet in bundle["packets"]:
                tags, values = node_args(packet)
                address = packet["address"]
                if address in ("/VMC/Ext/Root/Pos", "/VMC/Ext/Bone/Pos"):
                    assert tags == "sfffffff", tags  # f, never d
                    name = values[0]
                    assert name == "root" if address.endswith("Root/Pos") else name in HUMAN_BODY_BONES
                    seen.append(name)
                    kinds.add(is_finger_bone(name))
                elif address == "/VMC/Ext/OK":
                    assert (tags, values) == ("i", [1])  # i, never T/F
                    seen.append("OK")
                else:
                    assert address == "/VMC/Ext/T" and tags == "f"
                    times.append(values[0])
                    seen.append("T")
            assert len(kinds) <= 1, "body and finger bones share a bundle"
        assert sorted(seen) == sorted(["root", *info.humanoid_bones, "OK", "T"])
        hips = next(p for b in frame for p in b["packets"] if p["args"][0]["value"] == "Hips")
        w, x, y, z = expected.humanoid_rotations[0]
        np.testing.assert_array_equal([arg["value"] for arg in hips["args"][4:]], np.float32([x, -y, -z, w]))
    assert np.all(np.diff(times) > 0) and times[0] == 0.0


@pytest.mark.parametrize("send_root", [True, False])
def test_every_bone_carries_its_converted_pose(send_root: bool) -> None:
    """Each Bone/Pos (and Root/Pos) message holds pose_rows of its own bone: Unity position and x, y, z, w."""
    info = full_humanoid_info()
    publisher = VmcPublisher("127.0.0.1", UdpCollector().port, info, send_positions=send_root)
    rng = np.random.default_rng(3)
    for frame in synthetic_frames(info, 3):
        frame.humanoid_positions[:] = rng.normal(size=frame.humanoid_positions.shape)
        messages = [timed.message for bundle in publisher.frame_bundles(frame) for timed in OscPacket(bundle).messages]
        poses = {m.params[0]: np.array(m.params[1:], np.float32) for m in messages if m.address.endswith("/Pos")}
        assert len(poses) == len(info.humanoid_bones) + send_root
        for k, bone in enumerate(info.humanoid_bones):
            np.testing.assert_array_equal(
                poses[bone], pose_rows(frame.humanoid_positions[k], frame.humanoid_rotations[k])
            )
        if send_root:
            np.testing.assert_array_equal(poses["root"], pose_rows(frame.root_position, frame.root_rotation))
    publisher.close()


def test_bone_positions_are_rest_offsets_and_root_can_be_left_out() -> None:
    info = synthetic_info(30, 24)
    collector = UdpCollector()
    publisher = VmcPublisher("127.0.0.1", collector.port, info, send_positions=False)
    publish_paced(publisher, synthetic_frames(info, 10))
    publisher.close()
    datagrams = collector.wait_for(publisher.stats.datagrams)
    assert publisher.stats.frames == 10 and len(datagrams) == publisher.stats.datagrams
    messages = [timed.message for datagram in datagrams for timed in OscPacket(datagram).messages]
    addresses = {message.address for message in messages}
    assert addresses == {"/VMC/Ext/Bone/Pos", "/VMC/Ext/OK", "/VMC/Ext/T"}
    bones = [message for message in messages if message.address == "/VMC/Ext/Bone/Pos"]
    assert len(bones) == 10 * 24
    rest = to_unity_positions(np.array([0.0, 0.12, 0.01])).astype(np.float32)  # what synthetic_frames sets
    for message in bones:
        np.testing.assert_array_equal(message.params[1:4], rest)
        assert abs(np.linalg.norm(message.params[4:]) - 1.0) < 1e-6
