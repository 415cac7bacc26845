"""Bad input across the CLI, table-driven: each case gives one line that names the file and the problem,
exit code 2, no traceback and no output file (not even a temporary one). Unusual but valid audio (8-bit,
24-bit, float, 6 channels, 8 kHz, 96 kHz) must work. Complements test_cli_errors.py and test_stream_cli.py."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
import soxr
import torch

from gesturecast.model.geometry.bvh import read_bvh, write_bvh
from gesturecast.model.geometry.skeleton import Motion, select_joints
from gesturecast.model.nets.config import load_config
from gesturecast.model.nets.networks import GestureModel
from gesturecast.stream.cli import main
from helpers.corpus import TAKE

SECONDS = 1.0


class _RunsCode:
    """An object whose unpickling would run a shell command (it must never run)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple:
        return (os.system, (f"touch {self.marker}",))


def _clip(motion: Motion, frames: int) -> Motion:
    """The first `frames` frames of a motion."""
    return Motion(motion.skeleton, motion.rotations[:frames], motion.positions[:frames], motion.fps)


def _bvh_variants(folder: Path, source: Path) -> None:
    """Broken BVH exemplars derived from a take on the model's skeleton (60 frames of it)."""
    write_bvh(folder / "clip.bvh", _clip(read_bvh(source), 60))
    lines = (folder / "clip.bvh").read_text().splitlines(keepends=True)
    motion_at = next(i for i, line in enumerate(lines) if line.startswith("MOTION"))
    header, rows = lines[: motion_at + 3], lines[motion_at + 3 :]
    (folder / "text.bvh").write_text("Just some notes, saved with the wrong extension.\n")
    (folder / "binary.bvh").write_bytes(bytes(range(256)) * 8)
    (folder / "cut_header.bvh").write_text("".join(lines[: motion_at // 2]))
    (folder / "cut_rows.bvh").write_text("".join(header + rows[:20]) + rows[20][: len(rows[20]) // 3])
    (folder / "short_rows.bvh").write_text("".join(header) + "".join(r.rsplit(" ", 1)[0] + "\n" for r in rows))
    joint = next(i for i, line in enumerate(header) if "CHANNELS 3" in line)
    bad_count = header[:joint] + [header[joint].replace("CHANNELS 3", "CHANNELS 4")] + header[joint + 1 :]
    (folder / "channel_count.bvh").write_text("".join(bad_count + rows))
    (folder / "nan.bvh").write_text(
        "".join(header + rows[:10]) + "nan " + rows[10].split(" ", 1)[1] + "".join(rows[11:])
    )
    (folder / "one_frame.bvh").write_text("".join(header).replace("Frames: 60", "Frames: 1") + rows[0])
    full = read_bvh(folder / "clip.bvh")
    kept = [n for n in full.skeleton.names if not n.startswith(("LeftUpperArm", "LeftLowerArm", "LeftHand"))]
    write_bvh(folder / "no_left_arm.bvh", select_joints(full, kept))


def _wav_variants(folder: Path, source: Path) -> None:
    """Valid audio in unusual encodings, and broken or unusable audio files."""
    speech, rate = sf.read(source)
    speech = speech[: int(SECONDS * rate)]
    sf.write(folder / "u8.wav", speech, rate, subtype="PCM_U8")
    sf.write(folder / "pcm24.wav", speech, rate, subtype="PCM_24")
    sf.write(folder / "float.wav", speech, rate, subtype="FLOAT")
    sf.write(folder / "six_channels.wav", np.tile(speech[:, None], (1, 6)) * [1, 0.5, 0.2, 0, 0.1, 0.3], rate)
    for target in (8000, 96000, 4000):
        sf.write(folder / f"{target // 1000}k.wav", soxr.resample(speech, rate, target), target)
    (folder / "zero_bytes.wav").write_bytes(b"")
    (folder / "cut_header.wav").write_bytes((folder / "pcm24.wav").read_bytes()[:30])
    (folder / "png.wav").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4)
    sf.write(folder / "no_samples.wav", np.zeros((0, 2)), rate)
    for name, value in (("nan", np.nan), ("inf", np.inf)):
        broken = speech.copy()
        broken[len(broken) // 2] = value
        sf.write(folder / f"{name}.wav", broken, rate, subtype="FLOAT")


def _checkpoint_variants(folder: Path, model: Path, marker: Path) -> None:
    """Unusable checkpoints: truncated, empty, another config's weights, pickled code, not ours at all."""
    data = model.read_bytes()
    (folder / "cut.pt").write_bytes(data[: len(data) // 2])
    (folder / "zero_bytes.pt").write_bytes(b"")
    content = torch.load(model, weights_only=True)
    paper = GestureModel(load_config("paper"), int(content["pose_dim"]))
    torch.save({**content, "state_dict": paper.state_dict()}, folder / "paper_weights_small_config.pt")
    huge = {**content["config"], "generator": {**content["config"]["generator"], "gru_size": 100_000}}
    torch.save({**content, "config": huge}, folder / "huge_config.pt")  # ~200 GB of weights if built for real
    torch.save({**content, "styles": _RunsCode(marker)}, folder / "pickled_code.pt")
    torch.save(GestureModel(load_config("small"), int(content["pose_dim"])), folder / "whole_module.pt")
    torch.save(content["state_dict"], folder / "bare_state_dict.pt")


@pytest.fixture(scope="module")
def files(
    tmp_path_factory: pytest.TempPathFactory, data_dir: Path, synth_take: Path, trained_run: Path
) -> dict[str, Path]:
    """Every input file the table names, made once."""
    folder = tmp_path_factory.mktemp("bad_input")
    marker = folder / "pwned"
    _wav_variants(folder, data_dir / "speech/arctic_a0009.wav")
    _bvh_variants(folder, synth_take / f"{TAKE}.bvh")
    _checkpoint_variants(folder, trained_run / "model.pt", marker)
    (folder / "bad.toml").write_text("[skeleton\nname = 1\n")
    (folder / "unknown_key.toml").write_text('name = "mine"\n\n[generator]\nhiden = 64\n')
    (folder / "wrong_type.toml").write_text('name = "mine"\n[generator]\nhidden = "big"\n')
    (folder / "a_folder").mkdir()
    paths = {path.name.replace(".", "_"): path for path in folder.iterdir()}
    return {**paths, "model": trained_run / "model.pt", "marker": marker, "dir": folder}


GENERATE = ["generate", "--model", "{model}", "--wav", "{float_wav}", "--out", "{out}"]
STREAM = ["stream", "--model", "{model}", "--wav", "{float_wav}", "--fast", "--record", "{out}"]


def _with(base: list[str], **options: str) -> list[str]:
    """`base` with options replaced or added (option names use _ for -)."""
    argv = list(base)
    for name, value in options.items():
        flag = "--" + name.replace("_", "-")
        if flag in argv:
            argv[argv.index(flag) + 1] = value
        else:
            argv += [flag] if value == "" else [flag, value]
    return argv


# (id, argv, text the one-line error must contain)
ERRORS = [
    ("wav-zero-bytes", _with(GENERATE, wav="{zero_bytes_wav}"), "zero_bytes.wav: empty file (0 bytes)"),
    (
        "wav-truncated-header",
        _with(GENERATE, wav="{cut_header_wav}"),
        "cut_header.wav: not a readable audio file or truncated",
    ),
    ("wav-not-audio", _with(GENERATE, wav="{png_wav}"), "png.wav: not a readable audio file"),
    ("wav-is-a-folder", _with(GENERATE, wav="{a_folder}"), "a_folder: cannot read: it is a folder, not a regular file"),
    ("stream-wav-no-samples", _with(STREAM, wav="{no_samples_wav}"), "no_samples.wav: contains no audio samples"),
    ("wav-nan", _with(GENERATE, wav="{nan_wav}"), "nan.wav: contains NaN or infinite samples"),
    ("stream-wav-inf", _with(STREAM, wav="{inf_wav}"), "inf.wav: contains NaN or infinite samples"),
    ("wav-4khz", _with(GENERATE, wav="{4k_wav}"), "4k.wav: sample rate 4000 Hz is below"),
    ("style-not-bvh", _with(GENERATE, style="{text_bvh}"), "text.bvh:1: not a BVH file"),
    ("style-binary", _with(GENERATE, style="{binary_bvh}"), "binary.bvh:1: not a BVH file (binary data)"),
    ("style-truncated-header", _with(GENERATE, style="{cut_header_bvh}"), "cut_header.bvh:"),
    ("style-truncated-rows", _with(STREAM, style="{cut_rows_bvh}"), "cut_rows.bvh:"),
    ("style-row-too-short", _with(GENERATE, style="{short_rows_bvh}"), "short_rows.bvh:"),
    ("style-channel-count", _with(GENERATE, style="{channel_count_bvh}"), "channel_count.bvh:"),
    ("style-nan", _with(STREAM, style="{nan_bvh}"), "nan.bvh:"),
    ("style-one-frame", _with(GENERATE, style="{one_frame_bvh}"), "one_frame.bvh: style clip is too short"),
    (
        "style-lacks-joints",
        _with(GENERATE, style="{no_left_arm_bvh}"),
        "no_left_arm.bvh: style clip skeleton lacks joints the model needs: LeftUpperArm",
    ),
    ("model-truncated", _with(GENERATE, model="{cut_pt}"), "cut.pt: corrupt or not a gesturecast checkpoint"),
    ("model-zero-bytes", _with(STREAM, model="{zero_bytes_pt}"), "zero_bytes.pt: corrupt"),
    (
        "model-other-config",
        _with(GENERATE, model="{paper_weights_small_config_pt}"),
        "paper_weights_small_config.pt: inconsistent checkpoint: weights do not fit its config 'default'",
    ),
    (
        "model-huge-config",
        _with(STREAM, model="{huge_config_pt}"),
        "huge_config.pt: inconsistent checkpoint: weights do not fit",
    ),
    ("model-pickled-code", _with(STREAM, model="{pickled_code_pt}"), "pickled_code.pt: refused"),
    ("model-whole-module", _with(GENERATE, model="{whole_module_pt}"), "whole_module.pt: refused"),
    (
        "model-bare-state-dict",
        _with(GENERATE, model="{bare_state_dict_pt}"),
        "bare_state_dict.pt: not a gesturecast checkpoint",
    ),
    ("model-is-a-folder", _with(GENERATE, model="{a_folder}"), "a_folder: checkpoint not found"),
    ("skeleton-map-bad-toml", _with(STREAM, skeleton_map="{bad_toml}", vmc=""), "bad.toml:1: invalid TOML"),
    (
        "config-unknown-key",
        ["model-info", "--config", "{unknown_key_toml}"],
        "unknown_key.toml:4: unknown key 'generator.hiden'",
    ),
    ("config-wrong-type", ["model-info", "--config", "{wrong_type_toml}"], "wrong_type.toml:3:"),
    ("ws-unclosed-ipv6", _with(STREAM, ws="[::1"), "'[::1': expected [IPv6-ADDRESS]:PORT"),
    ("osc-port-zero", _with(STREAM, osc="localhost:0"), "port 0 is outside 1..65535"),
    ("vmc-unresolvable", _with(STREAM, vmc="no-such-host.invalid:39539"), "cannot resolve host 'no-such-host.invalid'"),
    ("ws-exposed-without-token", _with(STREAM, ws="0.0.0.0:8765"), "exposes the stream to the network: give --token"),
    (
        "ws-bad-address",
        _with(STREAM, ws="999.1.1.1:8765", token="a-long-enough-secret-token"),
        "cannot listen on 999.1.1.1:8765",
    ),
    (
        "mic-unknown-device-index",
        ["stream", "--model", "{model}", "--mic", "--device", "4711", "--record", "{out}"],
        ("4711", "no audio input", "PortAudio"),
    ),
    ("out-folder-missing", _with(GENERATE, out="{dir}/missing/out.bvh"), "missing/out.bvh: cannot write: folder"),
    ("out-is-a-folder", _with(GENERATE, out="{a_folder}"), "a_folder: cannot write: it is a folder"),
    ("record-is-a-folder", _with(STREAM, record="{a_folder}"), "a_folder: cannot write: it is a folder"),
]

# Run as real processes too (the interpreter's own error printing must not show up either).
IN_SUBPROCESS = {"model-pickled-code", "model-other-config"}


def _fill(argv: list[str], files: dict[str, Path], out: Path) -> list[str]:
    return [arg.format(**files, out=out) for arg in argv]


@pytest.mark.parametrize("name, argv, needle", ERRORS, ids=[case[0] for case in ERRORS])
def test_bad_input_is_one_line_exit_2_and_no_output(
    files: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    name: str,
    argv: list[str],
    needle: str | tuple[str, ...],
) -> None:
    torch.set_num_threads(1)
    out = tmp_path / "out.bvh"
    argv = _fill(argv, files, out)
    if name in IN_SUBPROCESS:
        done = subprocess.run(
            [sys.executable, "-m", "gesturecast.stream.cli", *argv], capture_output=True, text=True, timeout=300
        )
        code, err = done.returncode, done.stderr.strip()
        assert "Traceback" not in err and done.stdout.strip() == "", done
    else:
        code, err = main(argv), capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "error: " in err, err
    needles = needle if isinstance(needle, tuple) else (needle,)
    assert any(n in err for n in needles), err
    assert list(tmp_path.iterdir()) == [], "an output (or temporary) file was left behind"
    assert not files["marker"].exists(), "unpickling ran code"


# Unusual encodings, channel counts and rates that are valid input
WORKS = ["u8_wav", "pcm24_wav", "float_wav", "six_channels_wav", "8k_wav", "96k_wav"]


@pytest.mark.parametrize("wav", WORKS)
def test_unusual_but_valid_audio_generates(files: dict[str, Path], tmp_path: Path, wav: str) -> None:
    torch.set_num_threads(1)
    out = tmp_path / "out.bvh"
    assert main(_fill(_with(GENERATE, wav="{" + wav + "}"), files, out)) == 0
    motion = read_bvh(out)
    assert abs(motion.num_frames - SECONDS * 30) <= 1
    assert np.isfinite(motion.rotations).all() and np.isfinite(motion.positions).all()
    assert [p.name for p in tmp_path.iterdir()] == ["out.bvh"]


def test_six_channel_96khz_audio_streams(files: dict[str, Path], tmp_path: Path) -> None:
    """The streaming path resamples and mixes too: 6 channels at 96 kHz are recorded frame for frame."""
    torch.set_num_threads(1)
    six = tmp_path / "six96.wav"
    audio, rate = sf.read(files["six_channels_wav"])
    sf.write(six, soxr.resample(audio, rate, 96000), 96000, subtype="PCM_24")
    out = tmp_path / "out.bvh"
    assert main(_fill(_with(STREAM, wav=str(six)), files, out)) == 0
    assert abs(read_bvh(out).num_frames - SECONDS * 30) <= 1
