"""`gesturecast stream --energy F --mouth-gain F --gaze X,Y --control-osc PORT`: values out of range, a busy control
port, the face controls beside --no-face and a bad control port beside --avatars are one line and exit code 2, no
traceback; good values stream and reach the generator and the face."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from gesturecast.stream.cli import main
from gesturecast.stream.live.session import SessionOptions, build_engine
from helpers.data import ARCTIC

WAV = str(ARCTIC[0])


def _one_line_error(argv: list[str], capsys: pytest.CaptureFixture[str], expected: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and expected in err, err


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        (["--energy", "1.6"], "--energy must be a number from 0 to 1.5, got 1.6"),
        (["--energy", "-0.1"], "--energy must be a number from 0 to 1.5, got -0.1"),
        (["--energy", "nan"], "--energy must be a number from 0 to 1.5, got nan"),
        (["--mouth-gain", "2.5"], "--mouth-gain must be a number from 0 to 2, got 2.5"),
        (["--mouth-gain", "inf"], "--mouth-gain must be a number from 0 to 2, got inf"),
        (["--mouth-gain", "1.5", "--no-face"], "--mouth-gain scales the face: it cannot go with --no-face"),
        (["--control-osc", "70000"], "'70000': port 70000 is outside 1..65535"),
        (["--gaze", "1.5,0"], "--gaze must be X,Y with each a number from -1 to 1, got '1.5,0'"),
        (["--gaze=-0.5,-2"], "--gaze must be X,Y with each a number from -1 to 1, got '-0.5,-2'"),
        (["--gaze", "0.5"], "--gaze must be X,Y with each a number from -1 to 1, got '0.5'"),
        (["--gaze", "left,up"], "--gaze must be X,Y with each a number from -1 to 1, got 'left,up'"),
        (["--gaze", "nan,0"], "--gaze must be X,Y with each a number from -1 to 1, got 'nan,0'"),
        (["--gaze", "0.5,0.5", "--no-face"], "--gaze moves the face's eyes: it cannot go with --no-face"),
    ],
)
def test_bad_values_are_one_line(flags: list[str], expected: str, capsys: pytest.CaptureFixture[str]) -> None:
    _one_line_error(["stream", "--wav", WAV, "--fast", "--duration", "0.2", *flags], capsys, expected)


def test_a_busy_control_port_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        expected = f"--control-osc: cannot listen on udp://127.0.0.1:{port}: the port is in use"
        _one_line_error(["stream", "--wav", WAV, "--fast", "--control-osc", str(port)], capsys, expected)


def test_with_avatars_the_controls_are_checked_defaults_and_the_control_port_is_checked(
    tmp_path, capsys: pytest.CaptureFixture[str]
) -> None:
    avatars = tmp_path / "avatars.toml"
    avatars.write_text("", encoding="utf-8")
    expected = "'70000': port 70000 is outside 1..65535"
    _one_line_error(["stream", "--avatars", str(avatars), "--control-osc", "70000"], capsys, expected)
    expected = "--energy must be a number from 0 to 1.5, got 1.6"
    _one_line_error(["stream", "--avatars", str(avatars), "--energy", "1.6"], capsys, expected)
    expected = "--gaze moves the face's eyes: it cannot go with --no-face"
    _one_line_error(["stream", "--avatars", str(avatars), "--gaze", "0.5,0", "--no-face"], capsys, expected)
    _one_line_error(
        ["stream", "--avatars", str(avatars), "--energy", "0.5", "--gaze", "0.5,0"], capsys, "no [[avatar]]"
    )


def test_a_bad_value_in_a_subprocess_prints_no_traceback() -> None:
    command = [sys.executable, "-m", "gesturecast.stream.cli", "stream", "--wav", WAV, "--energy", "9"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.strip() == "gesturecast stream: error: --energy must be a number from 0 to 1.5, got 9.0"


def test_good_values_reach_the_generator_and_the_face(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["stream", "--wav", WAV, "--fast", "--duration", "0.3", "--energy", "0", "--mouth-gain", "2"]
    assert main([*argv, "--gaze=-1,0.5"]) == 0
    assert "streamed" in capsys.readouterr().out
    options = SessionOptions(wav=WAV, fast=True, energy=0.25, mouth_gain=0.5, gaze=(-1.0, 0.5), static_dir=None)
    engine, _ = build_engine(options, None)
    engine.close()
    assert engine.generator.energy == 0.25 and engine.face.mouth_gain == 0.5 and engine.face.gaze == (-1.0, 0.5)
