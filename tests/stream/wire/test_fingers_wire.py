"""Procedural fingers on the raw OSC and WebSocket wires: the raw OSC finger messages received on a UDP socket and
decoded by python-osc and the npm `osc` decoder, and the WebSocket frames of the four face/fingers combinations
read by real clients (a client that asks for neither gets exactly the GCF1 bytes)."""

from __future__ import annotations

import asyncio
import json
import struct
from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import pytest
from pythonosc.osc_packet import OscPacket
from websockets.asyncio.client import connect

from gesturecast.model.core.expressions import FACE_NAMES
from gesturecast.stream.wire.frame import FINGER_BONES, Frame, StreamInfo
from gesturecast.stream.wire.osc_publisher import (
    FINGER_SKELETON_ADDRESS,
    FINGERS_ADDRESS,
    MAX_DATAGRAM,
    OscPublisher,
)
from gesturecast.stream.wire.ws_protocol import decode_frame, frame_size, hello_message
from gesturecast.stream.wire.ws_server import WebSocketServer
from helpers.osc import (
    UdpCollector,
    decode_with_node,
    node_args,
    publish_paced,
    random_quaternions,
    synthetic_frames,
    synthetic_info,
)

FRAMES = 40
JOINTS, BONES = 30, 24


def fingers_info(face: bool = True) -> StreamInfo:
    return replace(synthetic_info(JOINTS, BONES), face=FACE_NAMES if face else (), fingers=FINGER_BONES)


def finger_frames(info: StreamInfo, count: int) -> Iterator[Frame]:
    """synthetic_frames with random face values and random unit finger rotations (on a stream with fingers)."""
    rng = np.random.default_rng(11)
    for frame in synthetic_frames(info, count):
        frame.face[:] = rng.uniform(0.0, 1.0, len(frame.face))
        if frame.finger_rotations is not None:
            frame.finger_rotations[:] = random_quaternions(rng, len(FINGER_BONES))
        yield frame


def received_fingers(messages: list[tuple[str, list]]) -> tuple[dict[int, list[float]], list[list]]:
    """Finger rotation floats per frame index (chunks joined in order) and the finger skeleton messages' values."""
    rotations: dict[int, list[float]] = {}
    skeletons = []
    for address, values in messages:
        if address == FINGERS_ADDRESS:
            chunks = rotations.setdefault(values[0], [])
            assert values[2] * 4 == len(chunks)  # the chunk's first finger bone
            chunks.extend(values[3:])
        elif address == FINGER_SKELETON_ADDRESS:
            skeletons.append(values)
    return rotations, skeletons


@pytest.mark.parametrize("limit", [MAX_DATAGRAM, 300])
def test_raw_osc_fingers_received_on_udp_and_decoded_by_python_osc(limit: int) -> None:
    """Every frame's 30 finger rotations arrive (in several chunks under a small datagram limit), and the skeleton
    description names the finger bones, first on frame 0 and then every `skeleton_every` frames."""
    info = fingers_info()
    collector = UdpCollector()
    publisher = OscPublisher("127.0.0.1", collector.port, info, skeleton_every=10, max_datagram=limit)
    publish_paced(publisher, finger_frames(info, FRAMES))
    publisher.close()
    datagrams = collector.wait_for(publisher.stats.datagrams)
    assert len(datagrams) == publisher.stats.datagrams and max(map(len, datagrams)) <= limit
    messages = []
    for datagram in datagrams:
        (timed,) = OscPacket(datagram).messages
        messages.append((timed.message.address, list(timed.message.params)))
    rotations, skeletons = received_fingers(messages)
    assert sorted(rotations) == list(range(FRAMES))
    for frame in finger_frames(info, FRAMES):
        got = np.array(rotations[frame.index], np.float32).reshape(-1, 4)
        np.testing.assert_array_equal(got, frame.finger_rotations.astype(np.float32))
    assert [values[0] for values in skeletons if values[3] == 0] == [0, 10, 20, 30]
    names: dict[int, list[str]] = {}
    for values in skeletons:
        assert values[2] == len(FINGER_BONES)
        names.setdefault(values[0], []).extend(values[4:])
    assert all(found == list(FINGER_BONES) for found in names.values()), names


def test_raw_osc_fingers_type_tags_by_npm_osc_and_none_without_fingers() -> None:
    info = fingers_info(face=False)

    def send(port: int) -> int:
        publisher = OscPublisher("127.0.0.1", port, info)
        publish_paced(publisher, finger_frames(info, 5))
        publisher.close()
        return publisher.stats.datagrams

    lines = decode_with_node(send)
    assert all("error" not in line for line in lines)
    tags = {line["packet"]["address"]: node_args(line["packet"])[0] for line in lines}
    assert tags[FINGERS_ADDRESS] == "ifi" + "f" * 4 * len(FINGER_BONES)
    assert tags[FINGER_SKELETON_ADDRESS] == "ifii" + "s" * len(FINGER_BONES)
    rotations, _ = received_fingers([(line["packet"]["address"], node_args(line["packet"])[1]) for line in lines])
    for frame in finger_frames(info, 5):
        np.testing.assert_array_equal(
            np.array(rotations[frame.index], np.float32).reshape(-1, 4), frame.finger_rotations.astype(np.float32)
        )
    bare = synthetic_info(JOINTS, BONES)
    publisher = OscPublisher("127.0.0.1", UdpCollector().port, bare)
    addresses = {OscPacket(d).messages[0].message.address for d in publisher.datagrams(next(synthetic_frames(bare, 1)))}
    publisher.close()
    assert not addresses & {FINGERS_ADDRESS, FINGER_SKELETON_ADDRESS}


def gcf1_bytes(frame: Frame) -> bytes:
    """Today's GCF1 frame, written out here from the layout (not with encode_frame)."""
    header = struct.pack(
        "<4sIdHHf", b"GCF1", frame.index, frame.time, JOINTS, BONES, np.float32(frame.audio_level).item()
    )
    parts = (frame.root_position, frame.root_rotation, frame.local_rotations, frame.world_positions)
    return header + b"".join(np.ravel(part).astype("<f4").tobytes() for part in (*parts, frame.humanoid_rotations))


QUERIES = {"": (False, False), "?face=1": (True, False), "?fingers=1": (False, True), "?face=1&fingers=1": (True, True)}


def test_ws_clients_get_the_layout_they_ask_for() -> None:
    """Four real clients, one per combination of ?face=1 and ?fingers=1: the hello's magic, names and frame size,
    and each frame's bytes (the plain client's equal today's GCF1 layout; the others that, then the face values
    when asked for, then the finger rotations when asked for)."""
    info = fingers_info()
    with WebSocketServer("127.0.0.1", 0, info=info) as server:

        async def scenario() -> tuple[list[dict], list[list[bytes]]]:
            url = f"ws://127.0.0.1:{server.port}/"
            clients = [await connect(url + query, compression=None) for query in QUERIES]
            hellos = [json.loads(await client.recv()) for client in clients]
            await asyncio.sleep(0.1)
            for frame in finger_frames(info, 10):
                server.publish(frame)
                await asyncio.sleep(1 / 30)
            received = []
            for client in clients:
                frames: list[bytes] = []
                while len(frames) < 10:
                    message = await asyncio.wait_for(client.recv(), 5)
                    if isinstance(message, bytes):
                        frames.append(message)
                received.append(frames)
                await client.close()
            return hellos, received

        hellos, received = asyncio.run(scenario())
    magics = {(False, False): "GCF1", (True, False): "GCF2", (False, True): "GCF3", (True, True): "GCF3"}
    for hello, frames, (face, fingers) in zip(hellos, received, QUERIES.values()):
        assert hello["binary"]["magic"] == magics[face, fingers]
        assert hello.get("face") == (list(FACE_NAMES) if face else None)
        assert hello.get("fingers") == (list(FINGER_BONES) if fingers else None)
        extra = (len(FACE_NAMES) if face else 0) + (4 * len(FINGER_BONES) if fingers else 0)
        assert hello["binary"]["frame_bytes"] == frame_size(JOINTS, BONES) + 4 * extra
        for data, frame in zip(frames, finger_frames(info, 10)):
            assert len(data) == hello["binary"]["frame_bytes"]
            tail = (frame.face.astype("<f4").tobytes() if face else b"") + (
                frame.finger_rotations.astype("<f4").tobytes() if fingers else b""
            )
            assert data == magics[face, fingers].encode() + gcf1_bytes(frame)[4:] + tail
            decoded = decode_frame(data, len(hello.get("face", [])), len(hello.get("fingers", [])))
            np.testing.assert_array_equal(decoded.humanoid_rotations, frame.humanoid_rotations.astype(np.float32))
            if fingers:
                np.testing.assert_array_equal(decoded.finger_rotations, frame.finger_rotations.astype(np.float32))
    assert hellos[0] == json.loads(hello_message(synthetic_info(JOINTS, BONES)))  # as before the face and fingers


def test_ws_fingers_asked_of_a_stream_without_them_is_plain_and_decoder_refuses_mixups() -> None:
    info = replace(synthetic_info(JOINTS, BONES), face=FACE_NAMES)
    with WebSocketServer("127.0.0.1", 0, info=info) as server:

        async def scenario() -> tuple[dict, bytes]:
            client = await connect(f"ws://127.0.0.1:{server.port}/?fingers=1", compression=None)
            hello = json.loads(await client.recv())
            await asyncio.sleep(0.1)
            frame = next(finger_frames(info, 1))
            server.publish(frame)
            data = await asyncio.wait_for(client.recv(), 5)
            while not isinstance(data, bytes):  # the style notice
                data = await asyncio.wait_for(client.recv(), 5)
            await client.close()
            return hello, data

        hello, data = asyncio.run(scenario())
    assert "fingers" not in hello and hello["binary"]["magic"] == "GCF1"
    assert data == gcf1_bytes(next(finger_frames(info, 1)))
    with_fingers = b"GCF3" + data[4:] + bytes(4 * 4 * len(FINGER_BONES))
    assert len(decode_frame(with_fingers, 0, len(FINGER_BONES)).finger_rotations) == len(FINGER_BONES)
    for blob, face, fingers in (
        (data, 0, 30),
        (with_fingers, 0, 0),
        (with_fingers, 11, 30),
        (with_fingers[:-4], 0, 30),
    ):
        with pytest.raises(ValueError):
            decode_frame(blob, face, fingers)
