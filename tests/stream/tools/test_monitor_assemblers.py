"""The monitor's pure assemblers, bytes in and frames out with no socket: raw OSC reassembly by index, VMC
frames ending at /VMC/Ext/T with forward kinematics for the plot, and WebSocket hello, style and frames."""

from __future__ import annotations

import json
import socket
import time

import numpy as np

from gesturecast.model.core.humanoid_bones import TREE_PARENT
from gesturecast.model.geometry.rotations import quat_apply, quat_from_axis_angle, quat_mul
from gesturecast.stream.tools.monitor import (
    FrameArrival,
    JointSelection,
    MonitorStats,
    OscAssembler,
    VmcAssembler,
    WsAssembler,
    fk_plan,
    tags_match,
    vmc_world_positions,
)
from gesturecast.stream.wire.osc_codec import decode_packet, encode_bundle, encode_message, iter_messages
from gesturecast.stream.wire.osc_publisher import FRAME_ADDRESS, frame_datagrams, skeleton_chunks, skeleton_datagrams
from gesturecast.stream.wire.vmc_publisher import BONE_ADDRESS, VmcPublisher, pose_rows
from gesturecast.stream.wire.ws_protocol import encode_frame, hello_message, style_message
from helpers.osc import synthetic_frames, synthetic_info


def arrivals(frames: list[FrameArrival]) -> MonitorStats:
    stats = MonitorStats()
    for frame in frames:
        stats.add(frame)
    return stats


def _osc_datagrams(count: int, joints: int = 100):
    """Per frame, the datagrams OscPublisher sends for a 100-joint skeleton (frame 0: 2 skeleton chunks first),
    and the frame's world positions."""
    info = synthetic_info(joints=joints, humanoid=24)
    chunks = skeleton_chunks(info)
    for frame in synthetic_frames(info, count):
        skeleton = skeleton_datagrams(info, chunks, frame.index, frame.time) if frame.index == 0 else []
        yield [*skeleton, *frame_datagrams(frame)], frame.world_positions.copy()


def _vmc_publisher(info) -> VmcPublisher:
    """A publisher whose bundles the tests take from frame_bundles (its socket sends nothing)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    return VmcPublisher("127.0.0.1", port, info=info)


# ---------------------------------------------------------------- raw OSC


def test_tags_match():
    assert tags_match("ifi" + "ffff" * 3, "ifi", "ffff")
    assert not tags_match("ifi" + "fff", "ifi", "ffff")
    assert tags_match("ififs", "ififs", "") and not tags_match("ififsf", "ififs", "")
    assert tags_match("ifii" + "si" * 2, "ifii", "si") and not tags_match("ifiisis", "ifii", "si")


def test_osc_frames_reassembled_incomplete_and_gaps_counted():
    selection = JointSelection(["joint005", "Joint099", "nope"])
    assembler = OscAssembler(selection)
    received, expected = [], {}
    for index, (datagrams, world) in enumerate(_osc_datagrams(12)):
        if index == 4:
            datagrams = datagrams[:-1]  # a lost position chunk: frame 4 cannot complete
        if index == 7:
            continue  # a lost frame: a gap
        expected[index] = world[[5, 99]]
        for datagram in datagrams:
            received += assembler.feed(datagram, time.monotonic())
    received += assembler.flush(time.monotonic())
    assert selection.names == ("Joint005", "Joint099") and selection.missing == ("nope",)
    assert "nope" in selection.note() and "Joint000" in selection.note()
    by_index = {frame.index: frame for frame in received}
    assert sorted(by_index) == [0, 1, 2, 3, 4, 5, 6, 8, 9, 10, 11]
    assert not by_index[4].complete and all(f.complete for i, f in by_index.items() if i != 4)
    assert by_index[0].datagrams == 2 + 2 + 2 + 2 and all(by_index[i].datagrams == 6 for i in (1, 2, 3, 5))
    assert max(frame.largest for frame in received) <= 1400
    for index, frame in by_index.items():
        if frame.complete:
            np.testing.assert_allclose(frame.sample, expected[index], atol=1e-6)  # float32 on the wire
    assert [frame.index for frame in received] == [0, 1, 2, 3, 5, 6, 4, 8, 9, 10, 11]  # 4 pushed out by 8
    summary = arrivals(received).summary("raw OSC", "test", 1.0)
    assert (summary.gaps, summary.missing, summary.late, summary.incomplete, summary.frames) == (1, 1, 0, 1, 11)
    assert assembler.undecodable == 0
    assert assembler.feed(b"not osc", 0.0) == [] and assembler.undecodable == 1


def test_osc_chunks_in_any_order_interleaved_frames_and_sizes():
    """Datagrams reversed within a frame and two frames interleaved still complete, with their own sizes."""
    assembler = OscAssembler(JointSelection(["Joint042"]))
    frames = list(_osc_datagrams(3))
    skeleton, first = frames[0][0][:2], frames[0][0][2:]
    received = []
    for datagram in skeleton + first[::-1]:
        received += assembler.feed(datagram, 1.0)
    for first, second in zip(frames[1][0], frames[2][0]):
        received += assembler.feed(first, 2.0) + assembler.feed(second, 2.0)
    assert [(f.index, f.complete, f.datagrams) for f in received] == [(0, True, 8), (1, True, 6), (2, True, 6)]
    for frame, (datagrams, world) in zip(received, frames):
        assert frame.size == sum(map(len, datagrams)) and frame.largest == max(map(len, datagrams))
        assert frame.joints == 100
        np.testing.assert_allclose(frame.sample, world[[42]], atol=1e-6)
    assert assembler.names[42] == "Joint042" and assembler.style == "calm" and received[0].time == 0.0
    assert assembler.flush(3.0) == []


def test_osc_foreign_messages_and_a_restart():
    assembler = OscAssembler()
    assert assembler.feed(encode_message("/avatar/parameters/x", 1.0), 0.0) == []
    assert assembler.feed(encode_message(FRAME_ADDRESS, 1, 0.5), 0.0) == []  # right address, wrong arguments
    assert (assembler.foreign, assembler.undecodable) == (2, 0)
    later = list(_osc_datagrams(501, joints=10))[500][0]
    assert assembler.feed(later[0], 1.0) == []  # frame 500 begins
    restart = list(_osc_datagrams(1, joints=10))[0][0]
    received = [frame for datagram in restart for frame in assembler.feed(datagram, 2.0)]
    assert [(f.index, f.complete) for f in received] == [(500, False), (0, True)]  # the restart pushes 500 out
    assert assembler.flush(3.0) == []


# ---------------------------------------------------------------- VMC


def test_vmc_forward_kinematics_on_a_known_pose():
    # right-handed: hips 1 m up, turned 90 degrees about +Z; the spine's 0.1 m rest offset then points to -X
    turn = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), np.pi / 2)
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    rows = np.concatenate(
        [
            pose_rows(np.array([[0.0, 0.0, 0.5]]), identity[None]),  # root 0.5 m forward
            pose_rows(
                np.array([[0.0, 1.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.2, 0.0]]), np.stack([turn, identity, identity])
            ),
        ]
    ).astype(float)
    world = vmc_world_positions(rows[None], (-1, 0, 1))
    np.testing.assert_allclose(world[0], [[0.0, 1.0, 0.5], [-0.1, 1.0, 0.5], [-0.3, 1.0, 0.5]], atol=1e-6)
    order, parents = fk_plan(
        {"Hips", "Spine", "Chest", "Neck", "Head", "LeftHand", "LeftShoulder", "LeftUpperArm", "LeftLowerArm"},
        ["Head", "LeftHand"],
    )
    assert order == (
        "Hips",
        "Spine",
        "Chest",
        "Neck",
        "Head",
        "LeftShoulder",
        "LeftUpperArm",
        "LeftLowerArm",
        "LeftHand",
    )
    assert parents == (-1, 0, 1, 2, 3, 2, 5, 6, 7)  # Neck and LeftShoulder hang from Chest (no UpperChest)


def test_vmc_frames_end_at_time_and_a_lost_end_is_noticed():
    info = synthetic_info(joints=30, humanoid=24)
    publisher = _vmc_publisher(info)
    selection = JointSelection(["Head", "leftupperarm"])
    assembler = VmcAssembler(selection, fps=30.0)
    frames = []
    try:
        for frame in synthetic_frames(info, 6):
            bundles = publisher.frame_bundles(frame)
            assert len(bundles) == 2
            if frame.index == 3:
                bundles = bundles[:1]  # its last bundle (with /VMC/Ext/T) is lost
            for bundle in bundles:
                frames += assembler.feed(bundle, time.monotonic())
    finally:
        publisher.close()
    assert [(f.index, f.complete) for f in frames] == [
        (0, True),
        (1, True),
        (2, True),
        (3, False),
        (4, True),
        (5, True),
    ]
    assert selection.names == ("Head", "LeftUpperArm") and len(assembler.names) == 24
    narrowed = JointSelection(["Head", "Joint003"])
    narrowed.resolve(["Hips", "Joint003", "Head"])
    narrowed.narrow({"Hips", "Head"})
    assert (narrowed.names, narrowed.indices, narrowed.missing) == (("Head",), (2,), ("Joint003",))
    samples = np.stack([f.sample for f in frames if f.sample is not None])
    assert assembler.plot_positions(samples).shape == (5, 2, 3)


def test_vmc_plot_positions_are_the_senders_world_positions():
    """What the VMC bytes place, by the monitor's forward kinematics, is where the sender's root and humanoid
    bones put each bone: walked here bone by bone in the right-handed frame."""
    info = synthetic_info(joints=30, humanoid=24)
    selected = ["Head", "LeftFoot", "RightHand", "Jaw"]
    assembler = VmcAssembler(JointSelection(selected), fps=30.0)
    publisher = _vmc_publisher(info)
    expected, samples = [], []
    try:
        for frame in synthetic_frames(info, 4):
            for bundle in publisher.frame_bundles(frame):
                samples += [f.sample for f in assembler.feed(bundle, 0.0)]
            world = {None: (frame.root_rotation.copy(), frame.root_position.copy())}
            for bone, rotation, offset in zip(info.humanoid_bones, frame.humanoid_rotations, frame.humanoid_positions):
                parent = TREE_PARENT[bone]
                while parent is not None and parent not in world:
                    parent = TREE_PARENT[parent]
                parent_rotation, parent_position = world[parent]
                world[bone] = quat_mul(parent_rotation, rotation), parent_position + quat_apply(parent_rotation, offset)
            expected.append([world[bone][1] for bone in selected])
    finally:
        publisher.close()
    assert len(samples) == 4
    np.testing.assert_allclose(assembler.plot_positions(np.stack(samples)), np.array(expected), atol=1e-5)


def test_vmc_foreign_undecodable_and_flush():
    info = synthetic_info(joints=30, humanoid=24)
    assembler = VmcAssembler()
    publisher = _vmc_publisher(info)
    try:
        first = publisher.frame_bundles(next(synthetic_frames(info, 1)))[0]
    finally:
        publisher.close()
    strange = VmcAssembler()
    assert strange.feed(encode_bundle([encode_message("/gesturecast/frame", 1)]), 0.0) == []
    assert strange.feed(b"\x00garbage", 0.0) == []
    assert (strange.foreign, strange.undecodable) == (1, 1) and strange.flush(1.0) == []
    assert assembler.feed(first, 1.0) == []  # the body bones, but no /VMC/Ext/T yet
    pushed = assembler.feed(first, 2.0)  # the same bones again: the first frame's end was lost
    assert [(f.index, f.complete, f.datagrams) for f in pushed] == [(0, False, 1)]
    flushed = assembler.flush(3.0)
    bones = sum(message.address == BONE_ADDRESS for message in iter_messages(decode_packet(first)))
    assert [(f.index, f.complete, f.joints) for f in flushed] == [(1, False, bones)] and assembler.flush(4.0) == []


# ---------------------------------------------------------------- WebSocket


def test_ws_hello_style_frames_and_bad_messages():
    info = synthetic_info(joints=30, humanoid=24)
    assembler = WsAssembler(JointSelection(["joint003", "Joint029"]))
    assert assembler.feed(hello_message(info), 0.0) == [] and assembler.names == info.joint_names
    assert assembler.fps == 30.0 and assembler.selection.indices == (3, 29)
    assert assembler.feed(style_message("lively"), 0.0) == [] and assembler.style == "lively"
    received, expected = [], []
    for frame in synthetic_frames(info, 3):
        payload = encode_frame(frame)
        received += assembler.feed(payload, 5.0 + frame.index)
        expected.append((frame.index, frame.time, frame.world_positions[[3, 29]].copy(), len(payload)))
    for frame, (index, stream_time, world, size) in zip(received, expected):
        assert (frame.index, frame.time, frame.arrival, frame.datagrams, frame.size, frame.joints) == (
            index,
            stream_time,
            5.0 + index,
            1,
            size,
            30,
        )
        np.testing.assert_allclose(frame.sample, world, atol=1e-6)
    assert assembler.feed(b"GCF1 truncated", 9.0) == [] and assembler.feed("{not json", 9.0) == []
    assert assembler.feed(json.dumps({"type": "news"}), 9.0) == [] and assembler.feed("[1, 2]", 9.0) == []
    assert (assembler.undecodable, assembler.foreign) == (2, 2) and assembler.flush(10.0) == []
