"""Per-avatar face, fingers, listening and live controls in the avatars file: real `gesturecast stream --avatars`
runs of the shipped model on real speech, each avatar received on its own UDP sockets and decoded with python-osc.
An avatar with face = false sends no face while another does, fingers = false sends no finger bones, energy = 0
moves far less than energy = 1 on the same audio; the command line's flags are the defaults of avatars without the
key; bad values are one line naming the file and the avatar; an edited key restarts that avatar alone."""

from __future__ import annotations

from dataclasses import astuple
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
from pythonosc.osc_packet import OscPacket

from gesturecast.model.core.errors import InputFileError
from gesturecast.stream.cli import main
from gesturecast.stream.live.avatars import AvatarRunner, LiveSettings, name_seed, parse_avatars
from gesturecast.stream.wire.frame import FINGER_BONES
from gesturecast.stream.wire.osc_publisher import FACE_ADDRESS, FINGERS_ADDRESS, POSITIONS_ADDRESS
from helpers.data import ARCTIC
from helpers.osc import UdpCollector

DURATION_S = "3"


def _avatar(name: str, osc: int, vmc: int | None = None, extra: str = "", wav: Path = ARCTIC[0]) -> str:
    """One [[avatar]] replaying `wav` (root locked) to raw OSC port `osc` (and VMC port `vmc`)."""
    text = f'[[avatar]]\nname = "{name}"\nwav = "{wav}"\nroot = "locked"\nosc = "127.0.0.1:{osc}"\n'
    return text + (f'vmc = "127.0.0.1:{vmc}"\n' if vmc is not None else "") + extra


def _messages(collector: UdpCollector) -> list:
    """Every OSC message the collector received, decoded with python-osc."""
    return [
        timed.message for datagram in collector.wait_for(10**9, timeout=1.0) for timed in OscPacket(datagram).messages
    ]


def _addresses(collector: UdpCollector) -> dict[str, int]:
    """How many messages of each address came."""
    counts: dict[str, int] = {}
    for message in _messages(collector):
        counts[message.address] = counts.get(message.address, 0) + 1
    return counts


def _positions(collector: UdpCollector) -> np.ndarray:
    """The joints' world positions (frames, J, 3) from /gesturecast/joints/pos, in frame order."""
    frames: dict[int, dict[int, np.ndarray]] = {}
    for message in _messages(collector):
        if message.address == POSITIONS_ADDRESS:
            index, _, start, *values = message.params
            frames.setdefault(index, {})[start] = np.array(values, dtype=np.float64).reshape(-1, 3)
    positions = np.stack([np.concatenate([chunks[k] for k in sorted(chunks)]) for _, chunks in sorted(frames.items())])
    assert len(positions) >= 80, len(positions)
    return positions


def _motion(collector: UdpCollector) -> float:
    """Mean distance the joints move per frame (metres)."""
    return float(np.linalg.norm(np.diff(_positions(collector), axis=0), axis=-1).mean())


def _bones(collector: UdpCollector) -> set[str]:
    """The names of every VMC bone that came."""
    return {message.params[0] for message in _messages(collector) if message.address == "/VMC/Ext/Bone/Pos"}


def _stream(path: Path, *flags: str) -> None:
    """`gesturecast stream --avatars path` of the shipped model, replayed as fast as it goes."""
    assert (
        main(["stream", "--model", "default", "--avatars", str(path), "--fast", "--duration", DURATION_S, *flags]) == 0
    )


def test_face_fingers_and_energy_per_avatar(tmp_path: Path) -> None:
    talker, quiet, still = UdpCollector(), UdpCollector(), UdpCollector()
    talker_vmc, quiet_vmc = UdpCollector(), UdpCollector()
    path = tmp_path / "avatars.toml"
    path.write_text(
        _avatar("talker", talker.port, talker_vmc.port)
        + _avatar("quiet", quiet.port, quiet_vmc.port, "face = false\nfingers = false\n")
        + _avatar("still", still.port, extra="energy = 0\n")
    )
    _stream(path)
    talker_motion, still_motion = _motion(talker), _motion(still)
    assert still_motion < 0.2 * talker_motion, (still_motion, talker_motion)
    spoken, silent = _addresses(talker), _addresses(quiet)
    assert spoken[FACE_ADDRESS] >= 80 and spoken[FINGERS_ADDRESS] >= 80, spoken
    assert FACE_ADDRESS not in silent and FINGERS_ADDRESS not in silent, silent
    assert set(FINGER_BONES) <= _bones(talker_vmc)
    quiet_bones = _bones(quiet_vmc)
    assert "LeftUpperArm" in quiet_bones and not set(FINGER_BONES) & quiet_bones, quiet_bones


def test_command_line_flags_are_the_defaults_of_avatars_without_the_key(tmp_path: Path) -> None:
    bare, own = UdpCollector(), UdpCollector()
    path = tmp_path / "avatars.toml"
    path.write_text(_avatar("bare", bare.port) + _avatar("own", own.port, extra="face = true\nenergy = 1\n"))
    _stream(path, "--no-face", "--no-fingers", "--energy", "0")
    bare_motion, own_motion = _motion(bare), _motion(own)
    assert bare_motion < 0.2 * own_motion, (bare_motion, own_motion)
    without, faced = _addresses(bare), _addresses(own)
    assert FACE_ADDRESS not in without and FINGERS_ADDRESS not in without, without
    assert faced[FACE_ADDRESS] >= 80 and FINGERS_ADDRESS not in faced, faced  # --no-fingers holds for both


def _face(collector: UdpCollector) -> dict[str, np.ndarray]:
    """Each face channel's value per frame, from /gesturecast/face (`i f` then name, value pairs)."""
    rows = [message.params[2:] for message in _messages(collector) if message.address == FACE_ADDRESS]
    assert len(rows) >= 80, len(rows)
    return {name: np.array([row[2 * k + 1] for row in rows]) for k, name in enumerate(rows[0][::2])}


def test_command_line_mouth_gain_and_gaze_are_the_defaults_of_avatars_without_the_key(tmp_path: Path) -> None:
    bare, own = UdpCollector(), UdpCollector()
    path = tmp_path / "avatars.toml"
    path.write_text(_avatar("bare", bare.port) + _avatar("own", own.port, extra="mouth_gain = 1\ngaze = [0, 0]\n"))
    _stream(path, "--mouth-gain", "0", "--gaze=1,0")
    gained, plain = _face(bare), _face(own)
    for mouth in ("aa", "ih", "ou", "ee", "oh", "mouthOpen"):
        assert gained[mouth].max() == 0.0, mouth
    assert plain["mouthOpen"].max() > 0.2
    assert gained["lookLeft"][60:].mean() > plain["lookLeft"][60:].mean() + 0.3, (gained["lookLeft"], plain["lookLeft"])


def test_listening_off_keeps_the_model_output_through_a_long_silence(tmp_path: Path) -> None:
    """Two avatars on 8 s of silence, alike but for listening (one sets listening = true, the other takes
    --no-listening; both seed 0): the same poses until the listening state begins (5 s), then the listener's nods
    and weight shift make them differ."""
    silence = tmp_path / "silence.wav"
    sf.write(silence, np.zeros(8 * 16000, dtype=np.float32), 16000)
    listener, deaf = UdpCollector(), UdpCollector()
    path = tmp_path / "avatars.toml"
    path.write_text(
        _avatar("listener", listener.port, extra="listening = true\nseed = 0\n", wav=silence)
        + _avatar("deaf", deaf.port, extra="seed = 0\n", wav=silence)
    )
    assert main(["stream", "--model", "default", "--avatars", str(path), "--fast", "--no-face", "--no-listening"]) == 0
    nodding, still = _positions(listener), _positions(deaf)
    assert len(nodding) == len(still) >= 200
    np.testing.assert_allclose(nodding[:140], still[:140], atol=1e-5)
    assert np.abs(nodding[190:] - still[190:]).max() > 0.01  # metres: a nod or the sway


def test_keys_and_defaults_are_parsed_into_each_avatar(tmp_path: Path) -> None:
    path = tmp_path / "avatars.toml"
    path.write_text(
        _avatar("a", 9001, extra="listening = false\nenergy = 1\nmouth_gain = 0.5\ngaze = [-0.5, 1]\n")
        + _avatar("b", 9002)
        + _avatar("c", 9003, extra="face = false\n")
    )
    defaults = LiveSettings(fingers=False, energy=0.25, mouth_gain=1.5, gaze=(0.5, 0.0))
    a, b, c = parse_avatars(path, defaults=defaults)
    assert astuple(a.live) == (
        True,
        False,
        False,
        1.0,
        0.5,
        (-0.5, 1.0),
    )
    assert astuple(b.live) == (
        True,
        False,
        True,
        0.25,
        1.5,
        (0.5, 0.0),
    )
    # no face: no default mouth gain or gaze
    assert (c.live.face, c.live.mouth_gain, c.live.gaze) == (False, 1.0, (0.0, 0.0))
    # no seed: a stable hash of the name, so avatars differ (and the same file repeats); a given seed is kept
    assert (
        (a.seed, b.seed, c.seed)
        == (name_seed("a"), name_seed("b"), name_seed("c"))
        == (1756872259, 1908338681, 112844655)
    )
    assert len({a.seed, b.seed, c.seed}) == 3
    seeded = tmp_path / "seeded.toml"
    seeded.write_text(_avatar("a", 9001, extra="seed = 0\n"))
    assert parse_avatars(seeded)[0].seed == 0
    plain = parse_avatars(path)[1]
    assert astuple(plain.live) == (
        True,
        True,
        True,
        1.0,
        1.0,
        (0.0, 0.0),
    )


BAD_KEYS = [
    ("energy = 2", "avatar 'a': energy must be a number from 0 to 1.5, got 2"),
    ("energy = -0.1", "energy must be a number from 0 to 1.5"),
    ("energy = nan", "energy must be a number from 0 to 1.5, got nan"),
    ('energy = "high"', "energy must be int or float"),
    ("mouth_gain = 2.5", "avatar 'a': mouth gain must be a number from 0 to 2, got 2.5"),
    ("gaze = [0, 1.5]", "avatar 'a': gaze x and y must be numbers from -1 to 1, got 0, 1.5"),
    ("gaze = [0.5]", "gaze must be [x, y], two numbers"),
    ('gaze = ["left", 0]', "gaze must be [x, y], two numbers"),
    ('gaze = "0,0"', "gaze must be list"),
    ("face = 0", "face must be bool"),
    ('fingers = "no"', "fingers must be bool"),
    ("listening = 1", "listening must be bool"),
    ("face = false\nmouth_gain = 1.5", "mouth_gain scales the face: it cannot go with face = false"),
    ("face = false\ngaze = [0.2, 0]", "gaze moves the face's eyes: it cannot go with face = false"),
]


@pytest.mark.parametrize("extra, needle", BAD_KEYS, ids=[extra for extra, _ in BAD_KEYS])
def test_bad_values_are_one_line_naming_the_file_and_the_avatar(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: str, needle: str
) -> None:
    path = tmp_path / "avatars.toml"
    path.write_text(_avatar("a", 9001, extra=extra + "\n"))
    assert main(["stream", "--model", "default", "--avatars", str(path), "--fast"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{path}:2: " in err and needle in err, err


def test_face_controls_without_a_face_are_refused_on_the_command_line_too(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "avatars.toml"
    path.write_text(_avatar("a", 9001, extra="mouth_gain = 1.5\n"))
    with pytest.raises(InputFileError, match=r"avatar 'a': mouth_gain scales the face: it cannot go with --no-face"):
        parse_avatars(path, defaults=LiveSettings(face=False))
    refusals = [
        (["--no-face", "--mouth-gain", "1.5"], "--mouth-gain scales the face: it cannot go with --no-face"),
        (["--no-face", "--gaze=0.5,0"], "--gaze moves the face's eyes: it cannot go with --no-face"),
        (["--energy", "2"], "--energy must be a number from 0 to 1.5, got 2.0"),
        (["--gaze=2,0"], "--gaze must be X,Y with each a number from -1 to 1"),
    ]
    for flags, needle in refusals:
        assert main(["stream", "--model", "default", "--avatars", str(path), "--fast", *flags]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and needle in err, (flags, err)


def test_an_edited_key_restarts_that_avatar_alone(tmp_path: Path) -> None:
    path = tmp_path / "avatars.toml"
    path.write_text(_avatar("a", 9001) + _avatar("b", 9002))
    runner = AvatarRunner(path, fast=True, status=None)
    try:
        first = runner.loop.engine("a")
        assert first.generator.energy == 1.0 and first.info.face
        path.write_text(
            _avatar("a", 9001, extra="energy = 0.5\nface = false\nlistening = false\n") + _avatar("b", 9002)
        )
        runner.reload_if_changed()
        assert runner.names == ("b", "a") and set(runner.summaries) == {"a"}  # b kept running
        again = runner.loop.engine("a")
        assert again is not first and again.generator.energy == 0.5 and again.info.face == ()
        path.write_text(
            _avatar("a", 9001, extra="energy = 0.5\nface = false\nlistening = false\n") + _avatar("b", 9002)
        )
        runner.reload_if_changed()  # rewritten as it was: nothing restarts
        assert runner.loop.engine("a") is again
    finally:
        runner.close()
