"""The Unity raw-OSC receiver (clients/unity/GesturecastOscReceiver.cs) outside Unity: compiled by Mono's mcs against
the stand-ins of the UnityEngine and OscJack types it uses (clients/unity/stubs), without warnings; then
stubs/ReceiverCheck.cs, a console program, drives it through the stub OscJack receive loop and prints one line per
check: reassembly and retargeting, malformed packets (a huge joint count among them), a restarted stream, a changed
skeleton, interpolation at 144 Hz across a lost frame, an avatar whose rest pose is not a T-pose, the face set on a
mesh's blendshapes through the name map (stubs/FaceCheck.cs), malformed face messages rejected, and the finger bones
posed by GesturecastFingers (stubs/FingersCheck.cs): relative to the avatar's rest, in step with the body, malformed
finger messages rejected, a restart followed, the bones the avatar lacks skipped."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from helpers.prerequisites import missing

UNITY_DIR = Path(__file__).resolve().parents[2] / "clients" / "unity"
SOURCES = [
    UNITY_DIR / "GesturecastOscReceiver.cs",
    UNITY_DIR / "GesturecastFace.cs",
    UNITY_DIR / "GesturecastFingers.cs",
    UNITY_DIR / "stubs/UnityEngineStubs.cs",
    UNITY_DIR / "stubs/OscJackStubs.cs",
]
SECTIONS = [
    "chunks and retargeting (interpolation off)",
    "malformed packets",
    "restart and skeleton change",
    "interpolation at 144 Hz",
    "a rest pose that is not a T-pose",
    "face blendshapes",
    "finger bones (interpolation off)",
    "malformed finger messages",
    "fingers in step with the body at 144 Hz, and a restart",
]
CHECKS = [UNITY_DIR / "stubs/ReceiverCheck.cs", UNITY_DIR / "stubs/FaceCheck.cs", UNITY_DIR / "stubs/FingersCheck.cs"]


@pytest.fixture(scope="module")
def check_output(tmp_path_factory: pytest.TempPathFactory) -> str:
    """What ReceiverCheck prints (it exits 0 only when every check passed)."""
    if shutil.which("mcs") is None or shutil.which("mono") is None:
        missing("Mono's C# compiler is not installed (Debian: apt-get install mono-mcs)")
    out = tmp_path_factory.mktemp("unity")
    library = subprocess.run(
        ["mcs", "-target:library", "-warn:4", f"-out:{out / 'receiver.dll'}", *map(str, SOURCES)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert library.returncode == 0, library.stdout + library.stderr
    assert "Gesturecast" not in library.stdout + library.stderr, library.stdout  # no warnings in the receiver
    check = subprocess.run(
        ["mcs", "-warn:4", f"-out:{out / 'check.exe'}", *map(str, SOURCES + CHECKS)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert check.returncode == 0, check.stdout + check.stderr
    run = subprocess.run(["mono", str(out / "check.exe")], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    return run.stdout


def section(output: str, name: str) -> list[str]:
    """The lines ReceiverCheck printed under the section `name`."""
    lines = output.splitlines()
    start = lines.index(f"-- {name}")
    stop = next((k for k in range(start + 1, len(lines)) if lines[k].startswith("-- ")), len(lines))
    return lines[start + 1 : stop]


def test_every_check_runs_and_passes(check_output):
    assert "FAIL" not in check_output and check_output.rstrip().endswith("all checks passed"), check_output
    assert [line[3:] for line in check_output.splitlines() if line.startswith("-- ")] == SECTIONS
    assert sum(line.startswith("ok    ") for line in check_output.splitlines()) == 75, check_output


def test_malformed_packets_never_stop_the_receive_loop(check_output):
    lines = section(check_output, "malformed packets")
    assert "ok    no callback threw: OscJack's receive loop would still be running" in lines
    assert "ok    each malformed message is rejected and counted: 19" in lines
    warnings = [line for line in lines if line.startswith("warning:")]
    assert len(warnings) == 1 and "joint count 2147483647" in warnings[0], lines
    assert "OscServer receive loop ended" not in check_output


def test_restart_and_skeleton_change_are_followed_and_reported(check_output):
    lines = section(check_output, "restart and skeleton change")
    assert any(line.startswith("ok    and shown at once") for line in lines), lines
    assert sum("a new stream started (frame index 0)" in line for line in lines) == 3, lines
    changed = [line for line in lines if "the skeleton changed" in line]
    assert changed[0] == (
        "log: GesturecastOscReceiver: the skeleton changed from 4 to 5 joints (new: LeftShoulder; "
        "gone: none); now 4 bones bound"
    ), lines
    assert len(changed) == 2 and "now 0 bones bound" in changed[1], lines


def test_interpolation_moves_every_display_frame(check_output):
    lines = section(check_output, "interpolation at 144 Hz")
    assert all(line.startswith(("ok", "log:")) for line in lines), lines
    assert any(line.startswith("ok    with it the arm moves on every 144 Hz frame") for line in lines), lines
    assert any(line.startswith("ok    after the stream stops it extrapolates at most two frames") for line in lines)


def test_the_face_sets_blendshapes_through_the_map(check_output):
    lines = [line for line in section(check_output, "face blendshapes") if line != "all checks passed"]
    assert all(line.startswith(("ok", "log:", "warning:")) for line in lines), lines
    assert any(line.startswith("ok    values 0..1 become blendshape weights 0..100") for line in lines), lines
    assert any(line.startswith("ok    unknown names are skipped") for line in lines), lines
    assert "ok    each malformed face message is rejected and counted: 12" in lines
    assert "ok    no face callback threw: OscJack's receive loop would still be running" in lines


def test_the_fingers_follow_the_stream_relative_to_the_rest(check_output):
    lines = section(check_output, "finger bones (interpolation off)")
    assert all(line.startswith(("ok", "log:")) for line in lines), lines
    assert "ok    the streamed T-pose (identity) leaves every finger bone at its own rest" in lines
    assert any(line.startswith("ok    a left finger flexed 90 deg about the source's -Z bends down") for line in lines)
    assert any(line.startswith("ok    a finger resting 30 deg forward bends straight down too") for line in lines)
    assert any(line.startswith("ok    the fingers ride on the posed hand") for line in lines), lines
    found = [line for line in lines if "finger bones found on the avatar" in line]
    assert len(found) == 1 and found[0].startswith("log: GesturecastFingers: 14 of 30 finger bones found"), lines
    assert "(missing: LeftRingDistal, LeftLittleProximal, " in found[0], found


def test_malformed_finger_messages_change_nothing(check_output):
    lines = section(check_output, "malformed finger messages")
    assert all(line.startswith(("ok", "log:", "warning:")) for line in lines), lines
    assert "ok    no finger callback threw: OscJack's receive loop would still be running" in lines
    assert "ok    each malformed finger message is rejected and counted: 29 of 29" in lines
    assert "ok    and none of them changed a finger or the description" in lines


def test_the_fingers_keep_step_with_the_body_and_follow_a_restart(check_output):
    lines = [line for line in section(check_output, SECTIONS[-1]) if line != "all checks passed"]
    assert all(line.startswith(("ok", "log:")) for line in lines), lines
    assert any(line.startswith("ok    the fingers are shown at the body's playback time") for line in lines), lines
    assert any(line.startswith("ok    and move on every 144 Hz frame") for line in lines), lines
    assert "ok    a restarted stream's fingers are shown at once: 10 deg" in lines
