"""Unity coordinates: the conversion and its inverse undo each other, are the X mirror, and are what VMC sends."""

from __future__ import annotations

import socket

import numpy as np

from gesturecast.model.geometry.rotations import quat_from_xyzw, quat_to_matrix
from gesturecast.stream.wire.osc_codec import decode_packet, iter_messages
from gesturecast.stream.wire.unity import (
    from_unity_positions,
    from_unity_quaternions,
    to_unity_positions,
    to_unity_quaternions,
)
from gesturecast.stream.wire.vmc_publisher import BONE_ADDRESS, ROOT_ADDRESS, VmcPublisher
from helpers.osc import random_quaternions, synthetic_frames, synthetic_info

MIRROR = np.diag([-1.0, 1.0, 1.0])
POSE_ADDRESSES = (BONE_ADDRESS, ROOT_ADDRESS)


def test_to_and_from_unity_are_exact_inverses() -> None:
    rng = np.random.default_rng(7)
    positions, quaternions = rng.normal(size=(50, 3)), random_quaternions(rng, 50)
    np.testing.assert_array_equal(from_unity_positions(to_unity_positions(positions)), positions)
    np.testing.assert_array_equal(to_unity_positions(from_unity_positions(positions)), positions)
    np.testing.assert_array_equal(from_unity_quaternions(to_unity_quaternions(quaternions)), quaternions)
    np.testing.assert_array_equal(to_unity_quaternions(from_unity_quaternions(quaternions)), quaternions)
    assert not np.allclose(to_unity_quaternions(quaternions), quaternions[..., [1, 2, 3, 0]])  # not a bare reorder


def test_conversion_is_the_x_mirror() -> None:
    """In Unity's frame a rotation R reads M R M (M mirrors X), so the Unity quaternion's matrix is M R M."""
    rng = np.random.default_rng(8)
    quaternions = random_quaternions(rng, 20)
    unity = to_unity_quaternions(quaternions)
    np.testing.assert_allclose(
        quat_to_matrix(quat_from_xyzw(unity)), MIRROR @ quat_to_matrix(quaternions) @ MIRROR, atol=1e-12
    )
    np.testing.assert_allclose(quat_to_matrix(from_unity_quaternions(unity)), quat_to_matrix(quaternions), atol=1e-12)
    np.testing.assert_array_equal(to_unity_positions(np.array([1.0, 2.0, 3.0])), [-1.0, 2.0, 3.0])


def test_vmc_messages_carry_the_conversion_and_invert_back() -> None:
    """Every Root/Pos and Bone/Pos message holds (-x, y, z) and (x, -y, -z, w) of the frame, as float32, and
    converting them back gives the frame's pose."""
    info = synthetic_info(joints=30, humanoid=24)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
        sink.bind(("127.0.0.1", 0))
        publisher = VmcPublisher("127.0.0.1", sink.getsockname()[1], info=info)
        try:
            for frame in synthetic_frames(info, 5):
                messages = [m for b in publisher.frame_bundles(frame) for m in iter_messages(decode_packet(b))]
                poses = {m.args[0]: np.array(m.args[1:8]) for m in messages if m.address in POSE_ADDRESSES}
                assert len(poses) == 1 + len(info.humanoid_bones)
                expected = {"root": (frame.root_position, frame.root_rotation)}
                expected.update(
                    (bone, (frame.humanoid_positions[k], frame.humanoid_rotations[k]))
                    for k, bone in enumerate(info.humanoid_bones)
                )
                for name, (position, (w, x, y, z)) in expected.items():
                    x_, y_, z_ = position
                    np.testing.assert_array_equal(poses[name], np.float32([-x_, y_, z_, x, -y, -z, w]))
                    np.testing.assert_allclose(from_unity_positions(poses[name][:3]), position, atol=1e-6)
                    np.testing.assert_allclose(from_unity_quaternions(poses[name][3:]), (w, x, y, z), atol=1e-6)
        finally:
            publisher.close()
