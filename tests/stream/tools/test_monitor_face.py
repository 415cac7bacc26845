"""The monitor prints the face: each status line ends with the newest mouth opening, vowels, blink and gaze when the
stream carries a face (raw OSC /gesturecast/face over a real socket, VMC Blend/Val, WebSocket GCF2 frames), and
nothing about a face when it carries none."""

from __future__ import annotations

import io
import json
import socket
import threading
import time

import numpy as np

from gesturecast.model.core.expressions import FACE_NAMES, VRM0_NAMES
from gesturecast.stream.tools.monitor import Monitor, MonitorOptions, OscAssembler, VmcAssembler, WsAssembler
from gesturecast.stream.wire.osc_codec import encode_bundle, encode_message
from gesturecast.stream.wire.osc_publisher import FaceMessage, frame_datagrams
from gesturecast.stream.wire.vmc_publisher import BLEND_ADDRESS
from gesturecast.stream.wire.ws_protocol import encode_frame, face_frame
from helpers.osc import synthetic_frames, synthetic_info

FACE = np.array([0.3, 0.0, 0.12, 0.0, 0.0, 1.0, 0.05, 0.0, 0.1, 0.0, 0.42])  # FACE_NAMES order
SHOWN = "face open .42 aa .30 ih .00 ou .12 ee .00 oh .00 blink 1.00 look U.05 L.10"


def test_the_status_lines_show_the_face_of_a_raw_osc_stream() -> None:
    info = synthetic_info(joints=6, humanoid=6)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    monitor = Monitor(MonitorOptions("osc", str(port), duration=30, idle=0.8))
    out = io.StringIO()
    thread = threading.Thread(target=monitor.run, args=(out,), daemon=True)
    thread.start()
    face = FaceMessage(FACE_NAMES)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        for frame in synthetic_frames(info, 50):
            faces = [face.encode(frame.index, frame.time, FACE)] if frame.index >= 10 else []
            for datagram in frame_datagrams(frame) + faces:
                sender.sendto(datagram, ("127.0.0.1", port))
            time.sleep(1 / 30)
    thread.join(timeout=30)
    lines = [line for line in out.getvalue().splitlines() if "fps" in line]
    assert lines and all(line.endswith(SHOWN) for line in lines[1:]), out.getvalue()
    assert monitor.assembler.foreign == 0 and monitor.stats.frames == 50


def test_vmc_blend_values_are_read_by_their_vrm0_names() -> None:
    assembler = VmcAssembler()
    blends = [
        encode_message(BLEND_ADDRESS, VRM0_NAMES[name], float(v))
        for name, v in zip(FACE_NAMES, FACE)
        if name in VRM0_NAMES
    ]
    assembler.feed(encode_bundle(blends), 0.0)
    assert assembler.face.text() == "face aa .30 ih .00 ou .12 ee .00 oh .00 blink 1.00 look U.05 L.10"


def test_websocket_face_frames_are_read_with_the_hello_names() -> None:
    info = synthetic_info(joints=6, humanoid=6)
    assembler = WsAssembler()
    assembler.feed(
        json.dumps({"type": "hello", "joint_names": list(info.joint_names), "fps": 30, "face": list(FACE_NAMES)}), 0.0
    )
    frame = next(synthetic_frames(info, 1))
    assert len(assembler.feed(face_frame(encode_frame(frame), FACE.astype(np.float32)), 0.0)) == 1
    assert assembler.face.text() == SHOWN and assembler.undecodable == 0


def test_no_face_no_face_text() -> None:
    info = synthetic_info(joints=6, humanoid=6)
    assembler = OscAssembler()
    for frame in synthetic_frames(info, 3):
        for datagram in frame_datagrams(frame):
            assembler.feed(datagram, 0.0)
    assert assembler.face.text() == ""
    bad = encode_message("/gesturecast/face", 1, 0.0, "aa")  # a name without its value
    assembler.feed(bad, 0.0)
    assert assembler.face.text() == "" and assembler.foreign == 1
