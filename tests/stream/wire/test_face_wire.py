"""The face on every wire: VMC Blend messages and the eye bones the gaze turns checked by the npm `osc` decoder,
the raw OSC face message by python-osc, the WebSocket GCF2 frame for clients that ask for it (old clients get GCF1
unchanged), and nothing of it on a stream without a face."""

from __future__ import annotations

import asyncio
import json
from collections.abc import Iterator
from dataclasses import replace

import numpy as np
from pythonosc.osc_message import OscMessage
from pythonosc.osc_packet import OscPacket
from websockets.asyncio.client import connect

from gesturecast.model.core.expressions import FACE_NAMES, VRM0_NAMES
from gesturecast.stream.wire.frame import Frame, StreamInfo
from gesturecast.stream.wire.osc_publisher import FACE_ADDRESS, MAX_DATAGRAM, OscPublisher
from gesturecast.stream.wire.unity import to_unity_positions, to_unity_quaternions
from gesturecast.stream.wire.vmc_publisher import (
    APPLY_ADDRESS,
    BLEND_ADDRESS,
    BONE_ADDRESS,
    EYE_BONES,
    VmcPublisher,
    gaze_rotation,
)
from gesturecast.stream.wire.ws_protocol import decode_frame, encode_frame, face_frame, frame_size, hello_message
from gesturecast.stream.wire.ws_server import WebSocketServer
from helpers.osc import UdpCollector, decode_with_node, node_args, publish_paced, synthetic_frames, synthetic_info

FRAMES = 60
VMC_NAMES = [VRM0_NAMES[name] for name in FACE_NAMES if name in VRM0_NAMES]


def face_info(bones: int = 24) -> StreamInfo:
    return replace(synthetic_info(30, bones), face=FACE_NAMES)


def face_frames(info: StreamInfo, count: int) -> Iterator[Frame]:
    """synthetic_frames with face values in [0, 1] (a few exactly 0 and 1)."""
    rng = np.random.default_rng(7)
    for frame in synthetic_frames(info, count):
        frame.face[:] = np.clip(rng.uniform(-0.2, 1.2, len(frame.face)), 0.0, 1.0)
        yield frame


def test_vmc_blend_values_and_one_apply_per_frame_decoded_by_npm_osc() -> None:
    info = face_info(55)

    def send(port: int) -> int:
        publisher = VmcPublisher("127.0.0.1", port, info)
        publish_paced(publisher, face_frames(info, FRAMES), pause=0.005)
        publisher.close()
        assert publisher.stats.send_errors == 0
        return publisher.stats.datagrams

    lines = decode_with_node(send)
    assert all("error" not in line for line in lines)
    assert max(line["size"] for line in lines) <= MAX_DATAGRAM
    frames, current = [], []
    for line in lines:
        addresses = [packet["address"] for packet in line["packet"]["packets"]]
        if APPLY_ADDRESS in addresses:  # the face's bundle holds the eye bones too
            eyes = [p["args"][0]["value"] for p in line["packet"]["packets"] if p["address"] == BONE_ADDRESS]
            assert eyes == list(EYE_BONES), addresses
        current += line["packet"]["packets"]
        if any(packet["address"] == "/VMC/Ext/T" for packet in line["packet"]["packets"]):
            frames.append(current)
            current = []
    assert len(frames) == FRAMES and not current
    for packets, expected in zip(frames, face_frames(info, FRAMES)):
        addresses = [packet["address"] for packet in packets]
        assert addresses.count(APPLY_ADDRESS) == 1
        blends = [node_args(packet) for packet in packets if packet["address"] == BLEND_ADDRESS]
        assert all(tags == "sf" for tags, _ in blends)
        assert [values[0] for _, values in blends] == VMC_NAMES
        assert max(k for k, a in enumerate(addresses) if a == BLEND_ADDRESS) < addresses.index(APPLY_ADDRESS)
        apply = packets[addresses.index(APPLY_ADDRESS)]
        assert apply["args"] == []
        eyes = [node_args(packet) for packet in packets if packet["address"] == BONE_ADDRESS]
        eyes = {values[0]: values[1:] for tags, values in eyes if tags == "sfffffff" and values[0] in EYE_BONES}
        rest = to_unity_positions(expected.humanoid_positions[[info.humanoid_bones.index(n) for n in EYE_BONES]])
        for name, position in zip(EYE_BONES, rest):
            np.testing.assert_allclose(eyes[name][:3], position, atol=1e-6)
            np.testing.assert_allclose(eyes[name][3:], to_unity_quaternions(gaze_rotation(expected.face)), atol=1e-6)
        values = np.array([values[1] for _, values in blends], np.float32)
        assert values.min() >= 0.0 and values.max() <= 1.0
        wanted = [FACE_NAMES.index(name) for name in FACE_NAMES if name in VRM0_NAMES]
        np.testing.assert_array_equal(values, expected.face[wanted].astype(np.float32))


def test_vmc_can_use_vrm1_names_and_sends_no_face_without_one() -> None:
    info = face_info()
    publisher = VmcPublisher("127.0.0.1", UdpCollector().port, info, vrm1_names=True)
    frame = next(face_frames(info, 1))
    messages = [timed.message for bundle in publisher.frame_bundles(frame) for timed in OscPacket(bundle).messages]
    assert [m.params[0] for m in messages if m.address == BLEND_ADDRESS] == [n for n in FACE_NAMES if n in VRM0_NAMES]
    publisher.close()
    bare = synthetic_info(30, 24)
    publisher = VmcPublisher("127.0.0.1", UdpCollector().port, bare)
    frame = next(synthetic_frames(bare, 1))
    addresses = {
        timed.message.address for bundle in publisher.frame_bundles(frame) for timed in OscPacket(bundle).messages
    }
    assert BLEND_ADDRESS not in addresses and APPLY_ADDRESS not in addresses
    publisher.close()


def test_raw_osc_face_message_decoded_by_python_osc() -> None:
    info = face_info()
    publisher = OscPublisher("127.0.0.1", UdpCollector().port, info)
    for frame in face_frames(info, 5):
        datagrams = publisher.datagrams(frame)
        assert max(len(d) for d in datagrams) <= MAX_DATAGRAM
        faces = [OscMessage(d) for d in datagrams if OscMessage(d).address == FACE_ADDRESS]
        assert len(faces) == 1
        params = faces[0].params
        assert params[0] == frame.index and params[1] == np.float32(frame.time)
        assert params[2::2] == list(FACE_NAMES)
        np.testing.assert_array_equal(np.array(params[3::2], np.float32), frame.face.astype(np.float32))
    publisher.close()
    bare = synthetic_info(30, 24)
    publisher = OscPublisher("127.0.0.1", UdpCollector().port, bare)
    assert all(OscMessage(d).address != FACE_ADDRESS for d in publisher.datagrams(next(synthetic_frames(bare, 1))))
    publisher.close()


def test_ws_face_frame_round_trip_and_hello() -> None:
    info = face_info()
    old = json.loads(hello_message(info))
    assert "face" not in old and old["binary"]["magic"] == "GCF1"
    assert hello_message(info) == hello_message(synthetic_info(30, 24))  # an old client sees no difference
    hello = json.loads(hello_message(info, face=True))
    assert hello["face"] == list(FACE_NAMES) and hello["binary"]["magic"] == "GCF2"
    assert hello["binary"]["body"][-1] == {"name": "face", "type": "float32", "shape": [len(FACE_NAMES)]}
    for frame in face_frames(info, 5):
        data = face_frame(encode_frame(frame), frame.face)
        assert len(data) == hello["binary"]["frame_bytes"] == frame_size(30, 24) + 4 * len(FACE_NAMES)
        decoded = decode_frame(data, face_count=len(FACE_NAMES))
        np.testing.assert_array_equal(decoded.face, frame.face.astype(np.float32))
        np.testing.assert_array_equal(decoded.humanoid_rotations, frame.humanoid_rotations.astype(np.float32))
        assert len(decode_frame(encode_frame(frame)).face) == 0


def test_ws_server_sends_the_face_only_to_clients_that_ask() -> None:
    info = face_info()
    with WebSocketServer("127.0.0.1", 0, info=info) as server:

        async def scenario() -> tuple[list, list]:
            url = f"ws://127.0.0.1:{server.port}/"
            clients = [await connect(url, compression=None), await connect(url + "?face=1", compression=None)]
            hellos = [json.loads(await client.recv()) for client in clients]
            await asyncio.sleep(0.1)
            for frame in face_frames(info, 10):
                server.publish(frame)
                await asyncio.sleep(1 / 30)
            received = []
            for client in clients:
                frames = []
                while len(frames) < 10:
                    message = await asyncio.wait_for(client.recv(), 5)
                    if isinstance(message, bytes):
                        frames.append(message)
                received.append(frames)
                await client.close()
            return hellos, received

        hellos, (plain, with_face) = asyncio.run(scenario())
    assert "face" not in hellos[0] and hellos[1]["face"] == list(FACE_NAMES)
    for old, new, frame in zip(plain, with_face, face_frames(info, 10)):
        assert old == encode_frame(frame)
        assert new == face_frame(encode_frame(frame), frame.face)
