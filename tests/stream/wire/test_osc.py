"""Raw OSC: the hand-built codec against python-osc, and the publisher checked by two independent decoders."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from pythonosc.osc_bundle_builder import IMMEDIATELY as IMMEDIATELY_PYTHON_OSC
from pythonosc.osc_bundle_builder import OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder
from pythonosc.osc_packet import OscPacket

from gesturecast.model.core.errors import GesturecastError
from gesturecast.stream.wire.osc_codec import (
    OscBundle,
    OscDecodeError,
    OscMessage,
    decode_packet,
    encode_bundle,
    encode_fixed_message,
    encode_message,
    iter_messages,
)
from gesturecast.stream.wire.osc_publisher import (
    MAX_DATAGRAM,
    OscPublisher,
    frame_datagrams,
    items_per_chunk,
    skeleton_chunks,
    skeleton_datagrams,
)
from helpers.osc import (
    UdpCollector,
    decode_with_node,
    node_args,
    publish_paced,
    synthetic_frames,
    synthetic_info,
)

# ---------------------------------------------------------------- the codec


def python_osc_message(address: str, *args: object) -> bytes:
    """The oracle: python-osc's builder for the same message (float arguments given as `f`)."""
    builder = OscMessageBuilder(address)
    for arg in args:
        kind = {int: "i", float: "f", str: "s", bytes: "b"}[type(arg)]
        builder.add_arg(arg, kind)
    return builder.build().dgram


@pytest.mark.parametrize(
    "args",
    [
        (),
        (1, 2.5, "", "a", "abc", "abcd", "abcde"),
        (-(2**31), 2**31 - 1, -0.0, 1e-30, 3.4e38),
        (b"\x00", b"x", b"wxyz", b"12345"),  # python-osc refuses empty blobs
        tuple(float(value) for value in np.random.default_rng(1).normal(size=700)),
    ],
)
def test_messages_equal_python_osc_bytes(args: tuple) -> None:
    assert encode_message("/gesturecast/test", *args) == python_osc_message("/gesturecast/test", *args)


def test_float_array_and_numpy_scalars_encode_like_python_values() -> None:
    values = np.random.default_rng(2).normal(size=(175, 4))
    expected = python_osc_message("/a/b", 7, 0.5, *(float(np.float32(v)) for v in values.ravel()))
    assert encode_message("/a/b", np.int64(7), np.float32(0.5), values) == expected
    assert encode_message("/a/b", np.int32(7), np.float64(0.5), values.astype(np.float32)) == expected


@pytest.mark.parametrize("shapes", [[(0,)], [(1,)], [(26, 4)], [(3,), (4,)]])
def test_fixed_messages_equal_the_general_encoder_and_python_osc(shapes: list[tuple[int, ...]]) -> None:
    rng = np.random.default_rng(4)
    arrays = [rng.normal(size=shape) for shape in shapes]
    fast = encode_fixed_message("/gesturecast/joints/rot", "ifi", (12, 0.4, -3), *arrays)
    assert fast == encode_message("/gesturecast/joints/rot", 12, 0.4, -3, *arrays)
    floats = (float(np.float32(v)) for a in arrays for v in a.ravel())
    assert fast == python_osc_message("/gesturecast/joints/rot", 12, 0.4, -3, *floats)
    with pytest.raises(ValueError, match="only i and f"):
        encode_fixed_message("/x", "is", (1, 2))


def test_bundles_equal_python_osc_bytes() -> None:
    built = [OscMessageBuilder("/a"), OscMessageBuilder("/b/c")]
    built[0].add_arg(1, "i")
    built[1].add_arg("root", "s")
    builder = OscBundleBuilder(IMMEDIATELY_PYTHON_OSC)
    for message in built:
        builder.add_content(message.build())
    assert encode_bundle([message.build().dgram for message in built]) == builder.build().dgram


@pytest.mark.parametrize("value", [True, False, np.bool_(True), np.array([True, False])])
def test_bools_are_refused_never_sent_as_true_false_tags(value: object) -> None:
    with pytest.raises(TypeError):
        encode_message("/x", value)


def test_decoder_reads_every_type_python_osc_writes() -> None:
    builder = OscMessageBuilder("/all")
    for value, kind in [
        (3, "i"),
        (1.5, "f"),
        ("hi", "s"),
        (b"\x01\x02", "b"),
        (2.25, "d"),
        (True, "T"),
        (False, "F"),
        (None, "N"),
        (-5, "h"),
    ]:
        builder.add_arg(value, kind)
    message = decode_packet(builder.build().dgram)
    assert message == OscMessage("/all", "ifsbdTFNh", (3, 1.5, "hi", b"\x01\x02", 2.25, True, False, None, -5))


def test_decoder_reads_nested_bundles() -> None:
    inner = encode_bundle([encode_message("/in", 1)], timetag=5)
    packet = decode_packet(encode_bundle([encode_message("/out", 2.0), inner]))
    assert isinstance(packet, OscBundle) and isinstance(packet.elements[1], OscBundle)
    assert [m.address for m in iter_messages(packet)] == ["/out", "/in"]
    assert packet.elements[1].timetag == 5


@pytest.mark.parametrize(
    "data",
    [
        b"",
        b"/abc",
        b"noslash\x00",
        b"/a\x00\x00,f\x00\x00\x00\x00",
        b"/a\x00\x00,q\x00\x00",
        b"#bundle\x00\x00\x00\x00\x00\x00\x00\x00\x01\x00\x00\x00\x09/a\x00\x00",
        encode_message("/a", 1) + b"\x00\x00\x00\x00",
    ],
)
def test_decoder_refuses_malformed_packets(data: bytes) -> None:
    with pytest.raises(OscDecodeError):
        decode_packet(data)


# ---------------------------------------------------------------- the publisher


def test_publisher_datagrams_decoded_by_npm_osc() -> None:
    info = synthetic_info(30, 24)

    def send(port: int) -> int:
        publisher = OscPublisher("127.0.0.1", port, info=info)
        publish_paced(publisher, synthetic_frames(info, 300))
        publisher.close()
        assert publisher.stats.send_errors == 0 and publisher.stats.frames == 300
        return publisher.stats.datagrams

    lines = decode_with_node(send)
    assert lines and all("error" not in line for line in lines)
    assert max(line["size"] for line in lines) <= MAX_DATAGRAM
    fixed_tags = {
        "/gesturecast/frame": "ififs",
        "/gesturecast/root": "if" + "f" * 7,
        "/gesturecast/skeleton": "ifii" + "si" * info.joint_count,
    }
    received: dict[str, dict[int, list[float]]] = {"/gesturecast/joints/rot": {}, "/gesturecast/joints/pos": {}}
    headers = []
    for line in lines:
        address = line["packet"]["address"]
        tags, values = node_args(line["packet"])
        if address in fixed_tags:
            assert tags == fixed_tags[address], address
        if address == "/gesturecast/skeleton":
            assert values[4::2] == list(info.joint_names) and values[5::2] == list(info.parents)
        elif address == "/gesturecast/frame":
            headers.append(values[0])
        elif address != "/gesturecast/root":
            assert tags[:3] == "ifi" and set(tags[3:]) == {"f"}, address
            chunks = received[address].setdefault(values[0], [])
            assert values[2] * (4 if address.endswith("rot") else 3) == len(chunks)  # chunk start index
            chunks.extend(values[3:])
    assert headers == list(range(300))  # every frame, in order, no gaps
    for frame in synthetic_frames(info, 300):
        rotations = np.array(received["/gesturecast/joints/rot"][frame.index]).reshape(-1, 4)
        positions = np.array(received["/gesturecast/joints/pos"][frame.index]).reshape(-1, 3)
        np.testing.assert_array_equal(rotations, frame.local_rotations.astype(np.float32))
        np.testing.assert_array_equal(positions, frame.world_positions.astype(np.float32))
        np.testing.assert_allclose(np.linalg.norm(rotations, axis=1), 1.0, atol=1e-6)


@pytest.mark.parametrize("joints", [30, 150])
def test_publisher_skeleton_every_n_frames_is_the_encoded_description(joints: int) -> None:
    """The stamped skeleton templates equal skeleton_datagrams byte for byte (150 joints take several messages)."""
    info = synthetic_info(joints, 24)
    publisher = OscPublisher("127.0.0.1", UdpCollector().port, info=info, skeleton_every=4)
    chunks = skeleton_chunks(info)
    assert len(chunks) == (1 if joints == 30 else 2)
    for frame in synthetic_frames(info, 9):
        frame.time = frame.index / 30 + 1000.25  # a time that is not a whole number
        expected = skeleton_datagrams(info, chunks, frame.index, frame.time) if frame.index % 4 == 0 else []
        assert publisher.datagrams(frame) == expected + frame_datagrams(frame)
        publisher.publish(frame)
    publisher.close()


@pytest.mark.parametrize("joints", [30, 150])
def test_publisher_datagrams_decoded_by_python_osc(joints: int) -> None:
    info = synthetic_info(joints, 24)
    collector = UdpCollector()
    publisher = OscPublisher("127.0.0.1", collector.port)
    publish_paced(publisher, synthetic_frames(info, 300))
    publisher.close()
    datagrams = collector.wait_for(publisher.stats.datagrams)
    assert len(datagrams) == publisher.stats.datagrams
    assert max(map(len, datagrams)) <= MAX_DATAGRAM
    rotations: dict[int, list[float]] = {}
    headers = []
    for datagram in datagrams:
        (timed,) = OscPacket(datagram).messages
        message = timed.message
        assert message.address.startswith("/gesturecast/")
        if message.address == "/gesturecast/frame":
            headers.append(message.params[0])
            assert message.params[2] == joints
        if message.address == "/gesturecast/joints/rot":
            rotations.setdefault(message.params[0], []).extend(message.params[3:])
    assert headers == list(range(300))
    chunk = items_per_chunk("/gesturecast/joints/rot", "ifi", 4)
    assert publisher.stats.datagrams == 300 * (
        2 + -(-joints // chunk) + -(-joints // items_per_chunk("/gesturecast/joints/pos", "ifi", 3))
    )
    quaternions = np.array([rotations[index] for index in range(300)]).reshape(300, joints, 4)
    np.testing.assert_allclose(np.linalg.norm(quaternions, axis=2), 1.0, atol=1e-6)


def test_receiver_down_is_counted_not_raised() -> None:
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # nothing listens there now: the kernel answers with ECONNREFUSED
    publisher = OscPublisher("127.0.0.1", port)
    for frame in synthetic_frames(synthetic_info(), 20):
        publisher.publish(frame)
        time.sleep(0.001)
    publisher.close()
    assert publisher.stats.frames == 20
    assert publisher.stats.send_errors > 0 and publisher.stats.last_error == "ECONNREFUSED"


def test_a_refusing_receiver_is_reported_once_then_periodically(monkeypatch: pytest.MonkeyPatch) -> None:
    import gesturecast.stream.wire.osc_publisher as osc_publisher

    monkeypatch.setattr(osc_publisher, "REFUSED_REPORT_S", 0.3)
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # nothing listens there: the kernel answers each datagram with ICMP port unreachable
    lines: list[str] = []
    sender = osc_publisher.UdpSender("127.0.0.1", port, "OSC", report=lines.append)
    started = time.monotonic()
    while time.monotonic() - started < 0.2:
        sender.send(b"x")
        time.sleep(0.002)
    assert lines == [
        f"OSC receiver 127.0.0.1:{port} refuses datagrams (ICMP port unreachable: nothing listens "
        "there); the stream goes on"
    ]
    while time.monotonic() - started < 0.45:
        sender.send(b"x")
        time.sleep(0.002)
    sender.close()
    assert len(lines) == 2 and lines[1].startswith(f"OSC receiver 127.0.0.1:{port} still refuses datagrams: ")
    assert sender.stats.send_errors > 10


def test_unresolvable_host_is_a_user_error() -> None:
    with pytest.raises(GesturecastError, match="cannot resolve"):
        OscPublisher("no-such-host.invalid", 9000)
