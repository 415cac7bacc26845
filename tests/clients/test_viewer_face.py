"""The viewer's face in the system's headless Chromium, against a live `gesturecast stream` replaying real speech
followed by silence: the panel's face readout and a dropped VRM's expressions (VRM 1.0 and 0.x avatars whose face
mesh has a morph target per expression) open the mouth while the speech plays and close it in the silence after
it (the viewer without a face, on GCF1 frames: test_viewer_vrm.py); and, for avatars whose look-at is bone-type,
the eye bones turn as far and the same way as the streamed look expressions when the gaze control looks away."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import soundfile as sf
from vrm_builder import EYED_AVATAR, FACE_NODE, build_vrm

from helpers.browser import Browser, StreamProcess, free_port

SAMPLE_RATE = 16000
SILENCE_SECONDS = 3.0
# The test avatars' expressions (morph target k for expression k): the five vowels, then the blink. The stream's
# other channels (gaze, mouthOpen) are ones these avatars lack, so the viewer must skip them.
EXPRESSIONS = ("aa", "ih", "ou", "ee", "oh", "blink")
MOUTH = EXPRESSIONS[:5]
READOUT = {"mouthOpen": "open", "aa": "aa", "ih": "ih", "ou": "ou", "ee": "ee", "oh": "oh", "blink": "blink"}
SETTLE_SECONDS = 0.6  # into the silence: the visemes' release has run its course
OPEN, CLOSED = 0.2, 0.05
MIN_SAMPLES = 12  # in each phase

# Installed in the page once an avatar is loaded: one sample for every frame whose face the avatar was given (the
# frame's audio time, the avatar's mouth expression values and the face mesh's mouth morph target influences, and
# the readout's bars, all as of that frame).
RECORDER = """
(() => {
  const preview = window.__gesturecast.overlays[0];
  const mouth = %(mouth)s;
  const bars = () => Object.fromEntries([...document.querySelectorAll("#face-bars .face-bar")]
    .map((bar) => [bar.dataset.name, parseFloat(bar.querySelector(".level span").style.height) / 100 || 0]));
  const samples = [];
  let seen = preview.faceFramesApplied;
  const timer = setInterval(() => {
    if (preview.faceFramesApplied === seen) return;
    seen = preview.faceFramesApplied;
    samples.push({
      time: preview.faceFrame.time,
      expressions: mouth.map((name) => preview.expressionValue(name)),
      morphs: preview.morphInfluences(%(face)s).slice(0, mouth.length),
      readout: bars(),
    });
  }, 10);
  window.__faceSamples = { samples, stop: () => clearInterval(timer) };
  return true;
})()
"""


# The eyes: for every frame whose face the avatar was given, its look values (lookLeft, lookRight, lookUp,
# lookDown) and the raw eye bones' local rotations (x, y, z, w), as skinned.
EYE_RECORDER = """
(() => {
  const preview = window.__gesturecast.overlays[0];
  const looks = ["lookLeft", "lookRight", "lookUp", "lookDown"].map((name) => preview.hello.face.indexOf(name));
  const samples = [];
  let seen = preview.faceFramesApplied;
  const timer = setInterval(() => {
    if (preview.faceFramesApplied === seen) return;
    seen = preview.faceFramesApplied;
    samples.push({
      looks: looks.map((index) => preview.faceFrame.face[index]),
      eyes: ["leftEye", "rightEye"].map((name) => preview.rawQuaternion(name)),
    });
  }, 10);
  window.__eyeSamples = { samples, stop: () => clearInterval(timer) };
  return true;
})()
"""
FULL_LOOK_DEG = 20.0  # the eyes' turn for a look value of 1 (model/features/eyes.py)
# Gaze targets sent (x, y), each with how far a frame's look values (lookLeft - lookRight, lookUp - lookDown) may
# be from it on either axis to count as holding it: the eye model's look-aways in the silence, up to half a full
# look in any direction, come on top of a target.
GAZES = (((0.0, 0.0), 0.15), ((1.0, 1.0), 0.6), ((-1.0, -1.0), 0.6))
# VRM 0.x models face -Z: the viewer's rotations (x, y, z, w) are turned round to (-x, y, -z, w) for them.
VRM0_FLIP = np.array([-1.0, 1.0, -1.0, 1.0])


@dataclass(frozen=True)
class SpeechThenSilence:
    """A WAV of real speech followed by digital silence, and where the silence starts (s) and the file ends."""

    path: Path
    speech_seconds: float
    period: float


@pytest.fixture(scope="module")
def speech_then_silence(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> SpeechThenSilence:
    """arctic_a0007 (16 kHz) followed by SILENCE_SECONDS of zeros; replayed with --loop, the stream's frame at
    audio time t hears the file at t modulo its length."""
    speech, rate = sf.read(data_dir / "speech" / "arctic_a0007.wav", dtype="float32")
    assert rate == SAMPLE_RATE and speech.ndim == 1
    audio = np.concatenate([speech, np.zeros(int(SILENCE_SECONDS * SAMPLE_RATE), np.float32)])
    path = tmp_path_factory.mktemp("face_wav") / "speech_then_silence.wav"
    sf.write(path, audio, SAMPLE_RATE, subtype="PCM_16")
    return SpeechThenSilence(path, len(speech) / SAMPLE_RATE, len(audio) / SAMPLE_RATE)


@dataclass
class Live:
    """A running stream and the port its WebSocket server (and the viewer) listens on."""

    server: StreamProcess
    port: int

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/"


@pytest.fixture(scope="module")
def live(trained_run: Path, speech_then_silence: SpeechThenSilence) -> Iterator[Live]:
    """`gesturecast stream --wav ... --loop --ws` with the face (the default) on a free port."""
    port = free_port()
    state = Live(StreamProcess(trained_run / "model.pt", speech_then_silence.path, port), port)
    try:
        yield state
    finally:
        state.server.stop()


def record_face(browser: Browser, wav: SpeechThenSilence) -> list[dict[str, Any]]:
    """Samples of the recorder above over at least one pass of the file, until there are MIN_SAMPLES in the speech
    and in the settled silence (the page samples only the frames it draws, fewer on a busy machine)."""
    browser.js(RECORDER % {"mouth": list(MOUTH), "face": repr(FACE_NODE)})
    enough = f"""(s => s.length > 1 && s[s.length - 1].time - s[0].time > {wav.period}
      && s.filter(x => x.time % {wav.period} < {wav.speech_seconds}).length >= {MIN_SAMPLES}
      && s.filter(x => {wav.speech_seconds + SETTLE_SECONDS} <= x.time % {wav.period}
        && x.time % {wav.period} <= {wav.period - 0.1}).length >= {MIN_SAMPLES})(window.__faceSamples.samples)"""
    browser.wait_for(enough, timeout=4 * wav.period + 10)
    return browser.js("(() => { window.__faceSamples.stop(); return window.__faceSamples.samples; })()")


def phases(samples: list[dict[str, Any]], wav: SpeechThenSilence) -> tuple[list[dict[str, Any]], ...]:
    """The samples while the speech plays, and those from SETTLE_SECONDS into the silence to (near) its end."""
    phase = [sample["time"] % wav.period for sample in samples]
    speaking = [s for s, t in zip(samples, phase) if t < wav.speech_seconds]
    silent = [s for s, t in zip(samples, phase) if wav.speech_seconds + SETTLE_SECONDS <= t <= wav.period - 0.1]
    return speaking, silent


def mouth_figures(samples: list[dict[str, Any]]) -> dict[str, float]:
    """The largest mouth value in `samples` of each kind: expression values, morph influences, readout bars."""
    return {
        "expressions": max(max(sample["expressions"]) for sample in samples),
        "morphs": max(max(sample["morphs"]) for sample in samples),
        "readout": max(max(sample["readout"][name] for name in ("mouthOpen", *MOUTH)) for sample in samples),
    }


def test_viewer_drives_the_avatars_face_and_the_readout_from_the_stream(
    live: Live, speech_then_silence: SpeechThenSilence, browser: Browser, tmp_path: Path
) -> None:
    """For a VRM 1.0 and a VRM 0.x avatar in turn, over one pass of the file: some mouth value over OPEN while the
    speech plays, and every one at most CLOSED from SETTLE_SECONDS into the silence to its end; the same for the
    readout, whose bars are there (labelled) and move."""
    wav = speech_then_silence
    browser.open(live.url)
    browser.wait_for("window.__gesturecast && window.__gesturecast.state.frame !== null", timeout=30)
    assert browser.js("window.__gesturecast.state.hello.face[0]") == "aa", "the viewer did not ask for the face"
    assert browser.js("document.getElementById('face').hidden") is False
    labels = browser.js(
        "[...document.querySelectorAll('#face-bars .face-bar')].map(bar => [bar.dataset.name, bar.textContent])"
    )
    assert labels == [list(item) for item in READOUT.items()], labels

    for version, label in (("1.0", "VRM 1.0"), ("0.0", "VRM 0.x")):
        path = tmp_path / f"face-{version}.vrm"
        path.write_bytes(build_vrm(version, meshes=True, expressions=EXPRESSIONS))
        browser.call("set_files", selector="#vrm-file", path=str(path))
        status = browser.wait_for(
            f"(t => t.startsWith({path.name + ':'!r}) && t)(document.getElementById('vrm-status').textContent)",
            timeout=30,
        )
        assert label in status and f"{len(EXPRESSIONS)} expressions" in status, status
        updates = browser.js("window.__gesturecast.face.updates")
        speaking, silent = phases(record_face(browser, wav), wav)
        assert browser.js("window.__gesturecast.face.updates") >= updates + 2 * MIN_SAMPLES, "the readout is still"
        opened, closed = mouth_figures(speaking), mouth_figures(silent)
        assert all(value > OPEN for value in opened.values()), f"{label}: the mouth never opened in speech: {opened}"
        assert all(value <= CLOSED for value in closed.values()), f"{label}: the mouth is open in silence: {closed}"
    assert browser.js("window.__gesturecast.connection.badMessages") == 0
    assert browser.call("page_errors") == []


def eye_angles(quaternions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Yaw towards the avatar's own left and pitch up (degrees) of where rotations (x, y, z, w; the stream's axes:
    +Z forward, +X the avatar's left) turn the eye's forward axis."""
    x, y, z, w = np.moveaxis(quaternions, -1, 0)
    forward = (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))
    return np.degrees(np.arctan2(forward[0], forward[2])), np.degrees(np.arcsin(np.clip(forward[1], -1, 1)))


def record_gaze(
    browser: Browser, gaze: tuple[float, float], slack: float, flip: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Send the gaze control and record until 10 frames hold it (their look values within `slack` of it on both
    axes); for those, the yaw and pitch their look values encode and their eye bones' (n, 2 eyes, 2), degrees."""
    browser.js(f"window.__gesturecast.connection.send({{type: 'gaze', x: {gaze[0]}, y: {gaze[1]}}})")
    browser.js(EYE_RECORDER)
    near = [f"Math.abs(s.looks[{2 * axis}] - s.looks[{2 * axis + 1}] - {gaze[axis]}) <= {slack}" for axis in (0, 1)]
    held = f"s => {' && '.join(near)}"
    browser.wait_for(f"window.__eyeSamples.samples.filter({held}).length >= 10", timeout=30)
    samples = browser.js(
        f"(() => {{ window.__eyeSamples.stop(); return window.__eyeSamples.samples.filter({held}); }})()"
    )
    looks = np.array([s["looks"] for s in samples])
    wanted = FULL_LOOK_DEG * np.stack([looks[:, 0] - looks[:, 1], looks[:, 2] - looks[:, 3]], axis=-1)
    eyes = np.stack(eye_angles(np.array([s["eyes"] for s in samples], dtype=float) * flip), axis=-1)
    return np.repeat(wanted[:, None], 2, axis=1), eyes


def test_viewer_turns_a_bone_look_at_avatars_eyes_with_the_gaze(live: Live, browser: Browser, tmp_path: Path) -> None:
    """For a VRM 1.0 and a VRM 0.x avatar with eye bones and a bone-type look-at (identity range maps; three-vrm
    loads a look-at only beside expressions, so they have those of the test above): as the gaze control looks ahead,
    far to the avatar's left and up, then far to its right and down, both eye bones turn by the yaw and pitch of
    each frame's look values (FULL_LOOK_DEG (lookLeft - lookRight), FULL_LOOK_DEG (lookUp - lookDown)): near
    straight ahead, then by at least FULL_LOOK_DEG (1 - slack) each way asked."""
    browser.open(live.url)
    browser.wait_for("window.__gesturecast && window.__gesturecast.state.frame !== null", timeout=30)
    try:
        for version, label in (("1.0", "VRM 1.0"), ("0.0", "VRM 0.x")):
            path = tmp_path / f"eyes-{version}.vrm"
            path.write_bytes(build_vrm(version, EYED_AVATAR, meshes=True, expressions=EXPRESSIONS, look_at="bone"))
            browser.call("set_files", selector="#vrm-file", path=str(path))
            status = browser.wait_for(
                f"(t => t.startsWith({path.name + ':'!r}) && t)(document.getElementById('vrm-status').textContent)",
                timeout=30,
            )
            assert label in status and "eyes follow the gaze" in status, status
            flip = VRM0_FLIP if version == "0.0" else np.ones(4)
            for gaze, slack in GAZES:
                wanted, eyes = record_gaze(browser, gaze, slack, flip)
                np.testing.assert_allclose(eyes, wanted, atol=0.1, err_msg=f"{label}, gaze {gaze}")
                if gaze == (0.0, 0.0):
                    assert np.abs(eyes).max() <= FULL_LOOK_DEG * slack + 0.1, f"{label}: the eyes look away"
                else:
                    turn = (np.sign(gaze) * eyes).min()
                    assert turn >= FULL_LOOK_DEG * (1.0 - slack) - 0.1, f"{label}: the eyes turn {turn:.1f}° to {gaze}"
    finally:
        browser.js("window.__gesturecast.connection.send({type: 'gaze', x: 0, y: 0})")
    assert browser.js("window.__gesturecast.connection.badMessages") == 0
    assert browser.call("page_errors") == []
