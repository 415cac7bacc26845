"""`gesturecast evaluate --reference-wav`: generated motion judged against a real take on its speech: the table,
JSON and PNGs the command writes, a take compared with itself, one-line errors for bad input, and the real ZEGGS
take's statistics (skipped when the take is absent)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gesturecast.model.evaluation.contact_sheet import FRAMES, LEFT_ARM, RIGHT_ARM, stick_figure
from gesturecast.model.evaluation.reference import (
    EXTRA_ROWS,
    REFERENCE,
    ReferenceOptions,
    cell,
    judge_against_reference,
    read_pauses,
)
from gesturecast.model.features.audio_io import MODEL_SR, load_audio
from gesturecast.model.features.humanlike import STATISTICS, energy_pauses
from gesturecast.model.geometry.bvh import read_bvh, write_bvh
from gesturecast.model.geometry.humanoid import humanoid_skeleton
from gesturecast.model.geometry.skeleton import Motion
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.nets.checkpoint import save_checkpoint
from gesturecast.model.synth.motion import synthesize_motion
from gesturecast.model.synth.style import preset
from gesturecast.stream.cli import main
from gesturecast.stream.tools.bench.inputs import RANDOM_STYLE, random_checkpoint_content
from helpers.data import DATA, write_real_speech
from helpers.png import read_png

SECONDS = 16.0
#: The real take's figures over 2-68.8 s with pauses from its WAV, rounded as the table prints them.
ZEGGS_067 = {
    "wrist_speed": "49.6",
    "wrist_height": "32.9",
    "above_mid": "81",
    "wrist_sideways_std": "11.3",
    "beyond_shoulder_p95": "30.7",
    "lr_height_corr": "0.17",
    "head_speed": "34",
    "trunk_lean_std": "2.5",
    "near_copy": "0",
    "pause_drops": "1 of 18",
}


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A procedural take on real speech (WAV, BVH on the humanoid, word timings as JSON) and a small checkpoint
    with random weights whose one named style is 'random'."""
    root = tmp_path_factory.mktemp("reference")
    wav = write_real_speech(root / "take.wav", SECONDS, lead=0.5)
    audio = load_audio(wav)
    pauses = energy_pauses(audio, MODEL_SR)
    phrases = list(zip([0.5] + [end for _, end in pauses], [start for start, _ in pauses] + [SECONDS]))
    motion, _, _ = synthesize_motion(audio, MODEL_SR, phrases, preset("energetic"), np.random.default_rng(0))
    write_bvh(root / "take.bvh", motion)
    words = [{"start": a, "end": b, "word": f"w{i}"} for i, (a, b) in enumerate(phrases)]
    (root / "take.json").write_text(json.dumps({"words": words}))
    save_checkpoint(root / "tiny.pt", random_checkpoint_content("small"))
    return {"wav": wav, "bvh": root / "take.bvh", "words": root / "take.json", "model": root / "tiny.pt", "root": root}


def _evaluate(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    """Run `gesturecast evaluate ARGV` in process; (exit code, stdout, stderr)."""
    code = main(["evaluate", *argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_cli_writes_the_table_json_and_plots(files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    out, plots = files["root"] / "cli.json", files["root"] / "plots"
    code, printed, err = _evaluate(
        capsys,
        *("--model", str(files["model"]), "--reference", str(files["bvh"]), "--reference-wav", str(files["wav"])),
        *("--reference-words", str(files["words"]), "--json", str(out), "--plots", str(plots)),
    )
    assert code == 0, err
    for label in [*STATISTICS.values(), *EXTRA_ROWS.values()]:
        assert label in printed
    header = next(line for line in printed.splitlines() if line.startswith("statistic"))
    assert header.split()[1:] == [REFERENCE, RANDOM_STYLE]
    report = json.loads(out.read_text())
    assert list(report["takes"]) == [REFERENCE, RANDOM_STYLE]
    assert report["pauses_from"] == "words of take.json" and report["span_s"][0] == 2.0
    assert report["span_s"][1] == pytest.approx(SECONDS, abs=0.05)
    reference = report["takes"][REFERENCE]
    assert reference["wrist_speed"] > 5.0 and reference["pauses_counted"] >= 1
    assert set(STATISTICS) | set(EXTRA_ROWS) <= set(reference)
    assert report["plots"] == [str(plots / "contact_sheet.png"), str(plots / "traces.png")]
    for path in report["plots"]:
        assert f"wrote {path}" in printed
        image = read_png(Path(path).read_bytes())
        colours = {tuple(c) for c in image.reshape(-1, 3)[::7]}
        assert LEFT_ARM in colours and RIGHT_ARM in colours
    sheet = read_png((plots / "contact_sheet.png").read_bytes())
    assert sheet.shape[1] > FRAMES * 60 and sheet.shape[0] > 4 * 100


def test_a_take_compared_with_itself_agrees(files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    generated = files["root"] / "generated.bvh"
    assert main(["generate", "--model", str(files["model"]), "--wav", str(files["wav"]), "--out", str(generated)]) == 0
    judged = judge_against_reference(
        PretrainedModel.load(files["model"]), ReferenceOptions(files["wav"], generated, styles=(RANDOM_STYLE,))
    )
    ours, theirs = judged.report["takes"][RANDOM_STYLE], judged.report["takes"][REFERENCE]
    assert ours["wrist_speed"] > 0.1
    for key in [*STATISTICS, *EXTRA_ROWS]:
        assert ours[key] == pytest.approx(theirs[key], rel=1e-3, abs=1e-3, nan_ok=True), key


def test_without_a_reference_only_the_generated_columns(
    files: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    out = files["root"] / "speech_only.json"
    code, printed, err = _evaluate(
        capsys, "--model", str(files["model"]), "--reference-wav", str(files["wav"]), "--json", str(out)
    )
    assert code == 0, err
    report = json.loads(out.read_text())
    assert report["reference"] is None and list(report["takes"]) == [RANDOM_STYLE]
    assert report["pauses_from"] == "energy of take.wav"
    assert REFERENCE not in printed.splitlines()[1]


def test_the_figures_drop_fingers_and_keep_the_humanoid_whole() -> None:
    skeleton = humanoid_skeleton()
    rest = Motion(
        skeleton,
        np.tile([1.0, 0.0, 0.0, 0.0], (150, skeleton.num_joints, 1)),
        np.broadcast_to(skeleton.offsets, (150, skeleton.num_joints, 3)).copy(),
        30.0,
    )
    figure = stick_figure(rest)
    ends = sum(j not in (skeleton.index("LeftHand"), skeleton.index("RightHand")) for j, _ in skeleton.end_sites)
    assert figure.points.shape == (150, skeleton.num_joints + ends, 3)
    left, right = figure.points[0, figure.wrists[0]], figure.points[0, figure.wrists[1]]
    assert left[0] > 50 and right[0] < -50 and abs(left[1] - right[1]) < 1e-6
    assert {colour for _, _, colour in figure.bones} >= {LEFT_ARM, RIGHT_ARM}


BAD = [
    (["--reference", "{root}/missing.bvh"], "missing.bvh: no such file"),
    (["--reference", "{words}"], "take.json"),
    (["--reference", "{root}"], "it is a folder"),
    (["--reference", str(DATA / "bvh" / "test_mocapbank.bvh")], "no left shoulder joint"),
    (["--reference", str(DATA / "bvh" / "test_freebvh.bvh")], "too short to judge"),
    (["--reference-words", "{root}/words.txt"], "must be .TextGrid, .tsv or .json"),
    (["--style", "nobody"], "unknown style 'nobody'"),
    (["--style", "random", "--style", "random"], "--style random is given twice"),
    (["--quick"], "--quick only works with --data, not with --reference-wav"),
    (["--data", "{root}"], "separate modes"),
    (["--seed", "-1"], "--seed must be"),
    (["--json", "{root}/nofolder/out.json"], "does not exist"),
]


@pytest.mark.parametrize(("extra", "message"), BAD, ids=[m for _, m in BAD])
def test_bad_input_is_one_line(
    files: dict[str, Path], capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    (files["root"] / "words.txt").write_text("0 1 hello\n")
    extra = [e.format(root=files["root"], words=files["words"]) for e in extra]
    code, _, err = _evaluate(capsys, "--model", str(files["model"]), "--reference-wav", str(files["wav"]), *extra)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("gesturecast evaluate: error: ") and message in err, err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--reference", "x.bvh"], "--reference needs --reference-wav"),
        ([], "give --data DIR --corpus SRC"),
        (["--data", "x"], "give one --corpus per --data"),
        (["--data", "x", "--corpus", "y", "--style", "calm"], "--style only works with --reference-wav"),
    ],
)
def test_mode_errors(capsys: pytest.CaptureFixture[str], argv: list[str], message: str) -> None:
    code, _, err = _evaluate(capsys, *argv)
    assert code == 2 and err.count("\n") == 1 and message in err, err


def test_zeggs_reference_column(zeggs_dir: Path, files: dict[str, Path]) -> None:
    options = ReferenceOptions(
        zeggs_dir / "067_Speech_2_x_1_0.wav", zeggs_dir / "067_Speech_2_x_1_0.bvh", styles=(RANDOM_STYLE,)
    )
    judged = judge_against_reference(PretrainedModel.load(files["model"]), options)
    reference = judged.report["takes"][REFERENCE]
    assert {key: cell(reference, key) for key in ZEGGS_067} == ZEGGS_067
    assert judged.report["span_s"] == pytest.approx([2.0, 68.8], abs=0.05)


def test_zeggs_pauses_from_a_textgrid(zeggs_dir: Path) -> None:
    wav, words = zeggs_dir / "001_Neutral_0_x_1_0.wav", zeggs_dir / "001_Neutral_0_x_1_0.TextGrid"
    pauses, source = read_pauses(wav, load_audio(wav), words)
    assert source == "words of 001_Neutral_0_x_1_0.TextGrid"
    assert len(pauses) > 10 and all(b > a for a, b in pauses) and pauses[0][0] >= 5.9


def test_zeggs_figures_have_no_fingers(zeggs_dir: Path) -> None:
    motion = read_bvh(zeggs_dir / "067_Speech_2_x_1_0.bvh")
    clip = Motion(motion.skeleton, motion.rotations[:150], motion.positions[:150], motion.fps)
    figure = stick_figure(clip)
    names = motion.skeleton.names
    fingers = [n for n in names if any(f in n for f in ("Thumb", "Index", "Middle", "Ring", "Pinky"))]
    assert len(names) == 75 and len(fingers) == 40
    assert figure.points.shape[1] <= 75 - 40 - 2 + len(motion.skeleton.end_sites)
    height = figure.points[0, :, 1].max() - figure.points[0, :, 1].min()
    assert 150 < height < 200
