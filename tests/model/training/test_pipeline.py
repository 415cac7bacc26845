"""prepare -> train -> checkpoint -> generate on the real ZEGGS take, through the library and the CLI."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
import torch
from bvh import Bvh  # an independent BVH reader from PyPI

from gesturecast.model.geometry.bvh import read_bvh, write_bvh
from gesturecast.model.nets.config import load_config
from gesturecast.model.training.dataset import PreparedData
from gesturecast.model.core.errors import InputFileError
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.training.prepare import PrepareOptions, prepare_dataset
from gesturecast.model.geometry.skeleton import Motion
from gesturecast.model.training.train import train, with_overrides
from gesturecast.stream.cli import main

from conftest import TRAIN_STEPS


def _metrics(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def test_prepared_take(prepared_zeggs):
    data = PreparedData.load(prepared_zeggs)
    (take,) = data.takes
    assert take.audio.shape == (2065, 81) and take.motion.shape == (2065, 24 * 15 + 6)
    assert data.manifest["takes"][0]["timing"] == "energy VAD"
    assert data.manifest["skeleton"]["names"][0] == "Hips" and len(data.manifest["skeleton"]["names"]) == 24
    assert len(data.manifest["full_skeleton"]["names"]) == 75
    kept = sum(b - a for a, b in take.segments)
    assert 0.5 * 2065 < kept < 2065  # silences were cut, most of the speech take is kept
    assert all(b > a for a, b in take.segments)
    assert np.isfinite(take.audio).all() and np.isfinite(take.motion).all()


def test_transcript_path_cuts_at_word_timings(data_dir, tmp_path):
    """The 121 s Neutral take has a TextGrid but no public BVH here: pair its audio with the 067 motion
    tiled to the same length, so prepare runs its transcript branch on real speech and real timings."""
    motion = read_bvh(data_dir / "zeggs/067_Speech_2_x_1_0.bvh")
    frames = int(121.43 * 30)
    tiled = Motion(motion.skeleton, np.resize(motion.rotations, (frames, *motion.rotations.shape[1:])),
                   np.resize(motion.positions, (frames, *motion.positions.shape[1:])), 30.0)
    src = tmp_path / "src"
    src.mkdir()
    write_bvh(src / "001_Neutral_0_x_1_0.bvh", tiled)
    for suffix in (".wav", ".TextGrid"):
        shutil.copy(data_dir / f"zeggs/001_Neutral_0_x_1_0{suffix}", src)
    prepare_dataset("folder", src, tmp_path / "out", load_config("small").data, PrepareOptions(workers=1, min_hand_speed=0))
    entry = json.loads((tmp_path / "out/manifest.json").read_text())["takes"][0]
    assert entry["timing"] == "transcript"
    first = entry["segments"][0]
    assert first[0] == pytest.approx((5.98 - 0.1) * 30, abs=1)  # the first word starts at 5.98 s
    assert len(entry["segments"]) > 1  # pauses over 0.5 s cut
    prepare_dataset("folder", src, tmp_path / "kept", load_config("small").data,
                    PrepareOptions(workers=1, min_hand_speed=0, max_silence=float("inf")))
    manifest = json.loads((tmp_path / "kept/manifest.json").read_text())
    (kept,) = manifest["takes"][0]["segments"]  # every pause kept: one segment from the first word to the last
    assert kept[0] == first[0] and manifest["options"]["max_silence"] is None  # null, not the non-JSON Infinity


def test_prepare_skips_bad_pairs_and_reports(data_dir, tmp_path, capsys):
    src = tmp_path / "src"
    src.mkdir()
    for suffix in (".bvh", ".wav"):
        (src / f"good{suffix}").symlink_to(data_dir / f"zeggs/067_Speech_2_x_1_0{suffix}")
    (src / "short.bvh").symlink_to(data_dir / "zeggs/067_Speech_2_x_1_0.bvh")
    sf.write(src / "short.wav", np.zeros(16000 * 10, dtype=np.float32), 16000)  # 10 s vs 68.8 s of motion
    (src / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    sf.write(src / "broken.wav", np.zeros(1600, dtype=np.float32), 16000)
    rc = main(["prepare", str(src), "--format", "folder", "--out", str(tmp_path / "out"), "--workers", "1"])
    out = capsys.readouterr().out
    assert rc == 1
    assert "skipped short:" in out and "short.wav" in out and "68.8" in out
    assert "skipped broken:" in out and "broken.bvh" in out
    assert [t["name"] for t in json.loads((tmp_path / "out/manifest.json").read_text())["takes"]] == ["good"]


def test_training_lowers_the_loss_and_logs_every_term(trained_run):
    records = _metrics(trained_run)
    assert [r["step"] for r in records] == list(range(1, TRAIN_STEPS + 1))
    for term in ("local_pos", "local_rot", "local_vel", "local_ang_vel", "world_pos", "world_vel", "fd_vel",
                 "speed_profile", "accel_profile", "place_profile", "turn_profile", "mirror_profile", "facing", "kl",
                 "loss"):
        assert all(np.isfinite(r[term]) for r in records), term
    losses = [r["loss"] for r in records]
    assert np.mean(losses[-10:]) < np.mean(losses[:10])


def test_resume_continues_exactly(prepared_zeggs, trained_run, tmp_path):
    torch.set_num_threads(1)
    cfg = with_overrides(load_config("small"), batch=8, log_every=1, checkpoint_every=15)
    run = tmp_path / "run"
    train(cfg, prepared_zeggs, run, max_steps=15)
    with pytest.raises(InputFileError, match="different config"):
        train(with_overrides(cfg, lr=1e-3), prepared_zeggs, run, max_steps=17, resume=True)
    train(with_overrides(cfg, checkpoint_every=1000), prepared_zeggs, run, max_steps=17, resume=True)  # cadence may change
    resumed = {r["step"]: r["loss"] for r in _metrics(run)}
    reference = {r["step"]: r["loss"] for r in _metrics(trained_run)}
    assert sorted(resumed) == list(range(1, 18))
    assert resumed[16] == reference[16] and resumed[17] == reference[17]


def test_init_starts_from_another_runs_weights(prepared_zeggs, trained_run, tmp_path):
    torch.set_num_threads(1)
    cfg = with_overrides(load_config("small"), batch=8, log_every=1)
    train(cfg, prepared_zeggs, tmp_path / "fresh", max_steps=1)
    train(cfg, prepared_zeggs, tmp_path / "tuned", max_steps=1, init=trained_run / "model.pt")
    fresh, tuned = _metrics(tmp_path / "fresh")[0], _metrics(tmp_path / "tuned")[0]
    reference = _metrics(trained_run)
    assert tuned["loss"] < fresh["loss"] and tuned["loss"] < reference[0]["loss"]  # it starts where that run ended
    with pytest.raises(InputFileError, match="do not fit"):
        train(load_config("paper"), prepared_zeggs, tmp_path / "other", max_steps=1, init=trained_run / "model.pt")


def test_checkpoint_loads_with_weights_only_and_has_styles(trained_run):
    model = PretrainedModel.load(trained_run / "model.pt")
    assert list(model.styles) == ["067_Speech_2_x_1_0"]
    mu, logvar = model.styles["067_Speech_2_x_1_0"]
    assert mu.shape == logvar.shape == (64,)
    samples = [model.style_embedding("067_Speech_2_x_1_0", seed=s, temperature=1.0) for s in (1, 2)]
    assert (samples[0] - samples[1]).abs().max() > 1e-3  # named styles keep their spread for variations
    assert model.full_skeleton.num_joints == 75 and model.skeleton.num_joints == 24
    rest = model.initial_pose()  # streams start at the data's rest pose, not at the mean (zeros)
    assert rest.shape == (model.layout.dim,) and rest.abs().max() > 0.1
    assert np.abs(model.motion_norm.invert(rest.double().numpy())[model.layout.velocities]).max() < 1e-4


def test_generate_writes_a_valid_bvh(data_dir, trained_run, tmp_path):
    out = tmp_path / "gen.bvh"
    wav = data_dir / "speech/arctic_a0007.wav"
    assert main(["generate", "--model", str(trained_run / "model.pt"), "--wav", str(wav), "--out", str(out)]) == 0
    duration = sf.info(wav).duration
    ours = read_bvh(out)
    theirs = Bvh(out.read_text())
    assert abs(ours.num_frames - 30 * duration) <= 1 and theirs.nframes == ours.num_frames
    assert ours.skeleton.num_joints == 75 and len(theirs.get_joints_names()) == 75
    assert np.isfinite(ours.rotations).all() and np.isfinite(ours.positions).all()
    assert theirs.frame_time == pytest.approx(1 / 30)
    values = np.array(theirs.frames, dtype=float)
    assert np.isfinite(values).all() and values.shape[1] == 228


def test_generate_variations_and_exemplar_style(data_dir, trained_run, tmp_path):
    out = tmp_path / "var.bvh"
    args = ["generate", "--model", str(trained_run / "model.pt"), "--wav", str(data_dir / "speech/arctic_a0009.wav"),
            "--style", str(data_dir / "zeggs/067_Speech_2_x_1_0.bvh"), "--out", str(out), "--variations", "2",
            "--seed", "3"]
    assert main(args) == 0
    a, b = read_bvh(tmp_path / "var_01.bvh"), read_bvh(tmp_path / "var_02.bvh")
    assert not np.allclose(a.rotations, b.rotations)
    assert main(args[:-6] + ["--out", str(tmp_path / "blend.bvh"), "--blend", "067_Speech_2_x_1_0:0.5"]) == 0


def test_distributed_training_under_torchrun(prepared_zeggs, tmp_path):
    """Two CPU processes (gloo) through torchrun: DistributedDataParallel trains, rank 0 alone writes."""
    import subprocess
    import sys

    run = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--standalone", "-m",
           "gesturecast.stream.cli", "train", "--config", "small", "--data", str(prepared_zeggs), "--out", str(run),
           "--max-steps", "3", "--log-every", "1", "--batch", "2", "--threads", "1"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.count("model written to") == 1
    assert [r["step"] for r in _metrics(run)] == [1, 2, 3]
    assert PretrainedModel.load(run / "model.pt").styles
