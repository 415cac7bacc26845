"""The energy, mouth-gain and gaze controls over WebSocket: a real client against a real paced stream of the shipped
model. Valid values reach the generator and the face; a value out of range, of the wrong type or with extra fields
gets an error reply to that client, changes nothing, and the frames keep their rhythm."""

from __future__ import annotations

import asyncio
import json
import threading

import numpy as np
import pytest
from websockets.asyncio.client import connect

from gesturecast.stream.live.session import SessionOptions, build_engine
from gesturecast.stream.wire.ws_protocol import (
    EnergyControl,
    GazeControl,
    MouthGainControl,
    ProtocolError,
    parse_control,
)
from helpers.browser import free_port
from helpers.data import ARCTIC
from helpers.ws import read_for

GOOD = [{"type": "energy", "value": 0.5}, {"type": "mouth_gain", "value": 1.5}, {"type": "gaze", "x": -0.5, "y": 1}]
BAD = [
    {"type": "energy", "value": 1.6},
    {"type": "energy", "value": True},
    {"type": "energy", "value": 0.5, "ramp": 2},
    {"type": "mouth_gain", "value": "loud"},
    {"type": "mouth_gain", "value": -0.1},
    {"type": "gaze", "x": 1.5, "y": 0},
    {"type": "gaze", "x": 0, "y": "up"},
    {"type": "gaze", "x": 0},
]


async def _session(port: int, sends: list[dict], watch_s: float) -> tuple[dict, list[dict], list[float]]:
    """Connect, send each control, then read for `watch_s`: the hello, the text replies, the gaps between frames."""
    async with connect(f"ws://127.0.0.1:{port}/", open_timeout=10) as client:
        hello = json.loads(await client.recv())
        for message in sends:
            await client.send(json.dumps(message))
        texts, arrivals = await read_for(client, watch_s)
    return hello, texts, list(np.diff(arrivals))


def test_energy_mouth_gain_and_gaze_over_websocket() -> None:
    options = SessionOptions(wav=str(ARCTIC[0]), loop=True, ws=f"127.0.0.1:{free_port()}", static_dir=None)
    engine, endpoints = build_engine(options, status=None)
    port = int(endpoints.ws_url.rsplit(":", 1)[1].strip("/"))
    stop = threading.Event()
    runner = threading.Thread(target=engine.run, kwargs={"stop": stop}, daemon=True)
    try:
        runner.start()
        hello, texts, gaps = asyncio.run(_session(port, GOOD + BAD, watch_s=1.5))
    finally:
        stop.set()
        runner.join(10)
    assert not runner.is_alive()
    assert {"energy", "mouth_gain", "gaze"} <= set(hello["controls"])
    errors = [text["message"] for text in texts if text["type"] == "error"]
    assert len(errors) == len(BAD), texts
    assert "refused control: energy value must be a number in [0.0, 1.5]" in errors
    assert "refused control: mouth_gain value must be a number in [0.0, 2.0]" in errors
    assert "refused control: gaze x must be a number in [-1.0, 1.0]" in errors
    assert "refused control: gaze y must be a number in [-1.0, 1.0]" in errors
    assert any("unexpected ['ramp']" in error for error in errors)
    assert any("gaze: missing ['y']" in error for error in errors)
    assert engine.generator.energy == 0.5 and engine.face.mouth_gain == 1.5 and engine.face.gaze == (-0.5, 1.0)
    assert engine.summary.controls_applied == 3 and engine.summary.controls_ignored == 0
    assert len(gaps) >= 20 and max(gaps) < 0.3, f"frames stalled for {max(gaps):.3f} s"


@pytest.mark.parametrize(
    ("text", "control"),
    [
        ('{"type": "energy", "value": 0}', EnergyControl(0.0)),
        ('{"type": "mouth_gain", "value": 2}', MouthGainControl(2.0)),
        ('{"type": "gaze", "x": -1, "y": 1.0}', GazeControl(-1.0, 1.0)),
    ],
)
def test_the_bounds_are_inclusive(text: str, control: object) -> None:
    assert parse_control(text) == control


@pytest.mark.parametrize("value", ["1e400", "-1e400", "NaN", "null", "[1]"])
def test_non_numbers_and_infinities_are_refused(value: str) -> None:
    with pytest.raises(ProtocolError):
        parse_control('{"type": "energy", "value": ' + value + "}")
