"""prepare -> train -> checkpoint -> generate on a take synthesised at test time, through the library and the CLI."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
import torch
from bvh import Bvh  # an independent BVH reader from PyPI

from gesturecast.model.core.errors import InputFileError
from gesturecast.model.features.hand_share import hand_reading
from gesturecast.model.features.transcripts import Word, read_words
from gesturecast.model.geometry.bvh import read_bvh, write_bvh
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.nets.config import load_config
from gesturecast.model.training.dataset import PreparedData
from gesturecast.model.training.prepare import PrepareOptions, prepare_dataset
from gesturecast.model.training.train import train, with_overrides
from gesturecast.stream.cli import main
from helpers.corpus import STYLE, TAKE, TRAIN_STEPS


def _metrics(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def _write_textgrid(path: Path, words: list[Word], duration: float) -> None:
    """Praat's long text format, one interval tier `words`: the words and the empty intervals between them."""
    edges = [0.0] + [t for w in words for t in (w.start, w.end)] + [duration]
    texts = [t for w in words for t in ("", w.text)] + [""]
    intervals = "".join(
        f'        intervals [{i + 1}]:\n            xmin = {a}\n            xmax = {b}\n            text = "{t}"\n'
        for i, (a, b, t) in enumerate(zip(edges, edges[1:], texts))
    )
    path.write_text(
        f'File type = "ooTextFile"\nObject class = "TextGrid"\n\nxmin = 0\nxmax = {duration}\n'
        f'tiers? <exists>\nsize = 1\nitem []:\n    item [1]:\n        class = "IntervalTier"\n'
        f'        name = "words"\n        xmin = 0\n        xmax = {duration}\n'
        f"        intervals: size = {len(texts)}\n{intervals}"
    )


def test_prepared_take(synth_take, prepared_take):
    frames = read_bvh(synth_take / f"{TAKE}.bvh").num_frames
    data = PreparedData.load(prepared_take)
    (take,) = data.takes
    assert take.audio.shape == (frames, 81) and take.motion.shape == (frames, 22 * 15 + 6)
    assert data.manifest["takes"][0]["timing"] == "transcript"
    assert data.manifest["skeleton"]["names"][0] == "Hips" and len(data.manifest["skeleton"]["names"]) == 22
    assert data.manifest["full_skeleton"] == data.manifest["skeleton"]  # the humanoid has no fingers to drop
    kept = sum(b - a for a, b in take.segments)
    assert 0.5 * frames < kept < frames  # silences were cut, most of the speech take is kept
    assert all(b > a for a, b in take.segments)
    assert np.isfinite(take.audio).all() and np.isfinite(take.motion).all()


def test_transcript_path_cuts_at_word_timings(synth_take, tmp_path):
    """The synthesised take's word timings, written as a Praat TextGrid (tier `words`, empty text = silence), so
    prepare runs its transcript branch through the TextGrid reader with known word times."""
    words = read_words(synth_take / f"{TAKE}.json")
    src = tmp_path / "src"
    src.mkdir()
    for suffix in (".bvh", ".wav"):
        shutil.copy(synth_take / f"{TAKE}{suffix}", src)
    _write_textgrid(src / f"{TAKE}.TextGrid", words, sf.info(src / f"{TAKE}.wav").duration)
    assert read_words(src / f"{TAKE}.TextGrid") == words
    config = load_config("default").data
    prepare_dataset("folder", src, tmp_path / "out", config, PrepareOptions(workers=1, min_hand_speed=0))
    entry = json.loads((tmp_path / "out/manifest.json").read_text())["takes"][0]
    assert entry["timing"] == "transcript"
    first = entry["segments"][0]
    assert words[0].start > 0.2 and first[0] == pytest.approx((words[0].start - 0.1) * 30, abs=1)
    assert len(entry["segments"]) > 1  # pauses over 0.5 s cut
    prepare_dataset(
        "folder", src, tmp_path / "kept", config, PrepareOptions(workers=1, min_hand_speed=0, max_silence=float("inf"))
    )
    manifest = json.loads((tmp_path / "kept/manifest.json").read_text())
    (kept,) = manifest["takes"][0]["segments"]  # every pause kept: one segment from the first word to the last
    assert kept[0] == first[0] and manifest["options"]["max_silence"] is None  # null, not the non-JSON Infinity


def test_prepare_skips_bad_pairs_and_reports(synth_take, tmp_path, capsys):
    """A take without word timings (cut by energy VAD), one whose audio is too short, one unreadable BVH."""
    src = tmp_path / "src"
    src.mkdir()
    for suffix in (".bvh", ".wav"):
        (src / f"good{suffix}").symlink_to(synth_take / f"{TAKE}{suffix}")
    (src / "short.bvh").symlink_to(synth_take / f"{TAKE}.bvh")
    sf.write(src / "short.wav", np.zeros(16000 * 10, dtype=np.float32), 16000)  # 10 s vs about 20 s of motion
    motion_s = read_bvh(src / "short.bvh").duration
    (src / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    sf.write(src / "broken.wav", np.zeros(1600, dtype=np.float32), 16000)
    rc = main(
        [
            "prepare",
            str(src),
            "--format",
            "folder",
            "--out",
            str(tmp_path / "out"),
            "--workers",
            "1",
            "--config",
            "default",
        ]
    )
    out = capsys.readouterr().out
    assert rc == 1
    assert "skipped short:" in out and "short.wav" in out and f"{motion_s:.2f} s" in out
    assert "skipped broken:" in out and "broken.bvh" in out
    (good,) = json.loads((tmp_path / "out/manifest.json").read_text())["takes"]
    assert good["name"] == "good" and good["timing"] == "energy VAD" and len(good["segments"]) > 1


def test_training_lowers_the_loss_and_logs_every_term(trained_run):
    records = _metrics(trained_run)
    assert [r["step"] for r in records] == list(range(1, TRAIN_STEPS + 1))
    for term in (
        "local_pos",
        "local_rot",
        "local_vel",
        "local_ang_vel",
        "world_pos",
        "world_vel",
        "fd_vel",
        "speed_profile",
        "accel_profile",
        "place_profile",
        "turn_profile",
        "mirror_profile",
        "facing",
        "kl",
        "loss",
    ):
        assert all(np.isfinite(r[term]) for r in records), term
    losses = [r["loss"] for r in records]
    assert np.mean(losses[-10:]) < np.mean(losses[:10])


def test_resume_continues_exactly(prepared_take, trained_run, tmp_path):
    torch.set_num_threads(1)
    cfg = with_overrides(load_config("default"), batch=8, log_every=1, checkpoint_every=15, choice_prior_windows=128)
    run = tmp_path / "run"
    train(cfg, prepared_take, run, max_steps=15)
    with pytest.raises(InputFileError, match="different config"):
        train(with_overrides(cfg, lr=1e-3), prepared_take, run, max_steps=17, resume=True)
    train(with_overrides(cfg, checkpoint_every=1000), prepared_take, run, max_steps=17, resume=True)  # new cadence
    resumed = {r["step"]: r["loss"] for r in _metrics(run)}
    reference = {r["step"]: r["loss"] for r in _metrics(trained_run)}
    assert sorted(resumed) == list(range(1, 18))
    assert resumed[16] == reference[16] and resumed[17] == reference[17]


def test_init_starts_from_another_runs_weights(prepared_take, trained_run, tmp_path):
    torch.set_num_threads(1)
    cfg = with_overrides(load_config("default"), batch=8, log_every=1, choice_prior_windows=64)
    train(cfg, prepared_take, tmp_path / "fresh", max_steps=1)
    train(cfg, prepared_take, tmp_path / "tuned", max_steps=1, init=trained_run / "model.pt")
    fresh, tuned = _metrics(tmp_path / "fresh")[0], _metrics(tmp_path / "tuned")[0]
    reference = _metrics(trained_run)
    assert tuned["loss"] < fresh["loss"] and tuned["loss"] < reference[0]["loss"]  # it starts where that run ended
    with pytest.raises(InputFileError, match="do not fit"):
        train(load_config("paper"), prepared_take, tmp_path / "other", max_steps=1, init=trained_run / "model.pt")


def test_checkpoint_loads_without_torch_objects_and_has_styles(trained_run):
    model = PretrainedModel.load(trained_run / "model.pt")
    assert list(model.styles) == [STYLE]
    mu, logvar = model.styles[STYLE]
    assert mu.shape == logvar.shape == (64,)
    samples = [model.style_embedding(STYLE, seed=s, temperature=1.0) for s in (1, 2)]
    assert np.abs(samples[0] - samples[1]).max() > 1e-3  # named styles keep their spread for variations
    assert model.full_skeleton.num_joints == 22 and model.skeleton.num_joints == 22
    rest = model.initial_pose()  # streams start at the data's rest pose, not at the mean (zeros)
    assert rest.shape == (model.layout.dim,) and np.abs(rest).max() > 0.1
    assert np.abs(model.motion_norm.invert(rest.astype(np.float64))[model.layout.velocities]).max() < 1e-4
    assert all(isinstance(w, np.ndarray) for w in model.weights.values())  # read as arrays, no torch objects


def test_the_checkpoint_reads_the_hands_and_an_exemplar_brings_its_hand(synth_take, trained_run, tmp_path):
    """Training set where the hand share is read (the arms' angular velocities, with the data's normaliser); an
    exemplar whose left arm is held still gets a choice prior favouring the right hand, and its mirror the left."""
    model = PretrainedModel.load(trained_run / "model.pt")
    dims, mean, std = hand_reading(model.skeleton.names, model.layout, model.motion_norm)
    np.testing.assert_array_equal(model.weights["choice_encoder.hand_dims"], dims)
    np.testing.assert_allclose(model.weights["choice_encoder.hand_mean"], mean, rtol=1e-6)
    np.testing.assert_allclose(model.weights["choice_encoder.hand_std"], std, rtol=1e-6)
    take = read_bvh(synth_take / f"{TAKE}.bvh")
    means = {}
    for held, name in (("Left", "right.bvh"), ("Right", "left.bvh")):
        still = take.rotations.copy()
        for joint in ("UpperArm", "LowerArm"):
            index = take.skeleton.index(f"{held}{joint}")
            still[:, index] = still[:1, index]
        write_bvh(tmp_path / name, dataclasses.replace(take, rotations=still))
        style = str(tmp_path / name)
        means[name] = model.choice_prior(style, model.style_distribution(style)[0])[0][-1]
    assert means["right.bvh"] > 1.0 and means["left.bvh"] < -1.0, means


def test_generate_writes_a_valid_bvh(data_dir, trained_run, tmp_path):
    out = tmp_path / "gen.bvh"
    wav = data_dir / "speech/arctic_a0007.wav"
    assert main(["generate", "--model", str(trained_run / "model.pt"), "--wav", str(wav), "--out", str(out)]) == 0
    duration = sf.info(wav).duration
    ours = read_bvh(out)
    theirs = Bvh(out.read_text())
    assert abs(ours.num_frames - 30 * duration) <= 1 and theirs.nframes == ours.num_frames
    assert ours.skeleton.num_joints == 22 and len(theirs.get_joints_names()) == 22
    assert np.isfinite(ours.rotations).all() and np.isfinite(ours.positions).all()
    assert theirs.frame_time == pytest.approx(1 / 30)
    values = np.array(theirs.frames, dtype=float)
    assert np.isfinite(values).all() and values.shape[1] == 6 + 21 * 3


def test_joints_dropped_for_training_come_back_in_the_output(synth_take, data_dir, tmp_path):
    """A [data] config dropping the toes: the model is trained on 20 joints and still writes all 22, toes at rest."""
    config = dataclasses.replace(load_config("default").data, drop=("*Toes",))
    prepare_dataset("folder", synth_take, tmp_path / "data", config, PrepareOptions(workers=1))
    manifest = json.loads((tmp_path / "data/manifest.json").read_text())
    assert len(manifest["skeleton"]["names"]) == 20 and len(manifest["full_skeleton"]["names"]) == 22
    checkpoint = train(with_overrides(load_config("small"), batch=2), tmp_path / "data", tmp_path / "run", max_steps=1)
    model = PretrainedModel.load(checkpoint)
    assert model.skeleton.num_joints == 20 and model.full_skeleton.num_joints == 22
    out = tmp_path / "gen.bvh"
    wav = data_dir / "speech/arctic_a0009.wav"
    assert main(["generate", "--model", str(checkpoint), "--wav", str(wav), "--out", str(out)]) == 0
    motion = read_bvh(out)
    toe = motion.skeleton.index("LeftToes")
    assert motion.skeleton.names == model.full_skeleton.names
    np.testing.assert_allclose(np.abs(motion.rotations[:, toe, 0]), 1.0, atol=1e-6)


def test_generate_variations_and_exemplar_style(data_dir, synth_take, trained_run, tmp_path):
    out = tmp_path / "var.bvh"
    args = [
        "generate",
        "--model",
        str(trained_run / "model.pt"),
        "--wav",
        str(data_dir / "speech/arctic_a0009.wav"),
        "--style",
        str(synth_take / f"{TAKE}.bvh"),
        "--out",
        str(out),
        "--variations",
        "2",
        "--seed",
        "3",
    ]
    assert main(args) == 0
    a, b = read_bvh(tmp_path / "var_01.bvh"), read_bvh(tmp_path / "var_02.bvh")
    assert not np.allclose(a.rotations, b.rotations)
    assert main(args[:-6] + ["--out", str(tmp_path / "blend.bvh"), "--blend", f"{STYLE}:0.5"]) == 0


def test_distributed_training_under_torchrun(prepared_take, tmp_path):
    """Two CPU processes (gloo) through torchrun: DistributedDataParallel trains, rank 0 alone writes."""
    import subprocess
    import sys

    run = tmp_path / "ddp"
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc_per_node",
        "2",
        "--standalone",
        "-m",
        "gesturecast.stream.cli",
        "train",
        "--config",
        "small",
        "--data",
        str(prepared_take),
        "--out",
        str(run),
        "--max-steps",
        "3",
        "--log-every",
        "1",
        "--batch",
        "2",
        "--threads",
        "1",
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.count("model written to") == 1
    assert [r["step"] for r in _metrics(run)] == [1, 2, 3]
    assert PretrainedModel.load(run / "model.pt").styles
