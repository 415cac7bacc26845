"""`gesturecast stream` with the face end to end (the shipped model, a real ARCTIC sentence): VMC Blend messages and
the raw OSC face message on real sockets, the face track beside the BVH with one row per recorded frame, and
`--no-face` sending and writing none of it."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from gesturecast.model.core.expressions import FACE_NAMES, VRM0_NAMES
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.stream.cli import main
from gesturecast.stream.wire.osc_codec import decode_packet, iter_messages
from helpers.data import ARCTIC
from helpers.osc import UdpCollector


def stream(tmp_path: Path, *extra: str) -> tuple[list, list, Path]:
    """Stream a0009 to an OSC and a VMC collector with --record; returns both messages lists and the BVH path."""
    osc, vmc, take = UdpCollector(), UdpCollector(), tmp_path / "take.bvh"
    args = ["stream", "--wav", str(ARCTIC[1]), "--fast", "--record", str(take)]
    assert main([*args, "--osc", f"127.0.0.1:{osc.port}", "--vmc", f"127.0.0.1:{vmc.port}", *extra]) == 0
    received = [collector.wait_for(10**9, timeout=0.5) for collector in (osc, vmc)]
    assert max(len(datagram) for datagrams in received for datagram in datagrams) <= 1400
    osc_messages, vmc_messages = ([m for d in data for m in iter_messages(decode_packet(d))] for data in received)
    return osc_messages, vmc_messages, take


def test_the_face_goes_out_on_every_wire_and_beside_the_recording(tmp_path: Path) -> None:
    osc_messages, vmc_messages, take = stream(tmp_path)
    frames = read_bvh(take).num_frames
    addresses = [m.address for m in vmc_messages]
    assert addresses.count("/VMC/Ext/Blend/Apply") == addresses.count("/VMC/Ext/T") == frames
    blends = [m for m in vmc_messages if m.address == "/VMC/Ext/Blend/Val"]
    assert {m.args[0] for m in blends} == set(VRM0_NAMES.values()) and len(blends) == frames * len(VRM0_NAMES)
    assert all(m.typetags == "sf" and 0.0 <= m.args[1] <= 1.0 for m in blends)
    assert max(m.args[1] for m in blends if m.args[0] == "A") > 0.3  # the mouth opens on the speech
    faces = [m for m in osc_messages if m.address == "/gesturecast/face"]
    assert [m.args[0] for m in faces] == list(range(frames))
    with open(take.with_name("take.face.csv"), newline="") as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["frame", "time", *FACE_NAMES]
    assert [int(row[0]) for row in rows[1:]] == list(range(frames))
    values = np.array([[float(v) for v in row[2:]] for row in rows[1:]])
    np.testing.assert_allclose(values, [m.args[3::2] for m in faces], atol=1e-4)


@pytest.mark.parametrize("extra", [("--no-face",)])
def test_no_face_sends_and_writes_none(tmp_path: Path, extra: tuple[str, ...]) -> None:
    osc_messages, vmc_messages, take = stream(tmp_path, *extra)
    assert read_bvh(take).num_frames > 0
    assert not any(m.address.startswith("/VMC/Ext/Blend") for m in vmc_messages)
    assert not any(m.address == "/gesturecast/face" for m in osc_messages)
    assert not take.with_name("take.face.csv").exists()
