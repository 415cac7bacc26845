"""The streaming generator: offline parity for any chunking, causality, determinism, style crossfades,
root modes, pausing and reset, on a tiny model trained for two steps on a synthesised take."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.features.motion_decoding import features_to_motion
from gesturecast.model.features.speech_features import samples_needed
from gesturecast.model.geometry.rotations import quat_apply, quat_inv, quat_mul
from gesturecast.model.inference.generate import generate_features
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.nets.config import load_config
from gesturecast.model.training.train import train, with_overrides
from gesturecast.stream.live.session import FAST_WAV_BLOCK_MS
from gesturecast.stream.live.streaming_generator import (
    Pose,
    StreamingGenerator,
    anchor_step,
    decode_frames,
    decode_streams,
)
from helpers.corpus import TAKE

SR = 16000


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    """One intra-op thread: the machine is shared, and inference is meant to run on one."""
    torch.set_num_threads(1)


@pytest.fixture(scope="module")
def tiny_model(prepared_take: Path, tmp_path_factory: pytest.TempPathFactory) -> PretrainedModel:
    """The default config (with the choice latent) trained for two steps on the synthesised take (weights nearly
    random, which is fine here)."""
    cfg = with_overrides(load_config("default"), batch=2, log_every=1, checkpoint_every=2, choice_prior_windows=64)
    return PretrainedModel.load(train(cfg, prepared_take, tmp_path_factory.mktemp("tiny_model") / "run", max_steps=2))


@pytest.fixture(scope="module")
def speech(data_dir: Path) -> np.ndarray:
    """A real 4 s read-speech clip at 16 kHz."""
    return load_audio(data_dir / "speech" / "arctic_a0007.wav")


def _style(model: PretrainedModel) -> str:
    return next(iter(model.styles))


def _stream(generator: StreamingGenerator, audio: np.ndarray, chunk: int) -> list[Pose]:
    """All poses of `audio` pushed in chunks of `chunk` samples."""
    poses: list[Pose] = []
    for start in range(0, audio.shape[0], chunk):
        poses += generator.push(audio[start : start + chunk])
    return poses


def _features(poses: list[Pose]) -> np.ndarray:
    return np.stack([p.features for p in poses])


def test_anchor_step_is_bounded_and_returns_home() -> None:
    offset, decay, radius = np.zeros(3), float(np.exp(-1 / 60)), 50.0
    path = []
    for _ in range(600):  # 20 s walking 5 units per frame in +x
        offset = anchor_step(offset, np.array([5.0, 0.0, 0.0]), decay, radius)
        path.append(np.linalg.norm(offset))
    assert max(path) <= radius + 1e-9 and path[-1] == pytest.approx(radius)
    assert all(b >= a for a, b in zip(path, path[1:]))  # smooth: no jumps back
    for _ in range(300):  # 10 s standing still: back near the origin (5 time constants)
        offset = anchor_step(offset, np.zeros(3), decay, radius)
    assert np.linalg.norm(offset) < radius * np.exp(-4.9)


@pytest.mark.parametrize("chunk", [1, 533, 4096])
def test_streaming_equals_offline(tiny_model: PretrainedModel, speech: np.ndarray, chunk: int) -> None:
    style = _style(tiny_model)
    offline = generate_features(tiny_model, speech, tiny_model.style_embedding(style))
    poses = _stream(StreamingGenerator(tiny_model, style, root_mode="free"), speech, chunk)
    assert [p.index for p in poses] == list(range(offline.shape[0]))
    np.testing.assert_allclose([p.time for p in poses], np.arange(offline.shape[0]) / 30.0)
    torch.testing.assert_close(torch.from_numpy(_features(poses)), torch.from_numpy(offline), atol=1e-4, rtol=1e-5)
    motion = features_to_motion(offline, tiny_model.layout, tiny_model.skeleton, tiny_model.fps)
    world_rot, world_pos = motion.world()
    np.testing.assert_allclose(np.stack([p.world_positions for p in poses]), world_pos, atol=1e-3, rtol=0)
    np.testing.assert_allclose(np.stack([p.world_rotations for p in poses]), world_rot, atol=1e-5, rtol=0)
    np.testing.assert_allclose(np.stack([p.local_positions for p in poses]), motion.positions, atol=1e-3, rtol=0)
    assert np.abs(world_pos[-1, 0] - world_pos[0, 0]).max() > 1e-3  # the root really moved


def test_the_block_size_leaves_every_pose_bit_identical(tiny_model: PretrainedModel, speech: np.ndarray) -> None:
    """A microphone's 10 ms blocks and the 16-frame blocks of a --fast WAV replay (session.FAST_WAV_BLOCK_MS) give
    the same poses to the last bit, so the replay's block size changes its speed, not its output."""
    style = _style(tiny_model)
    blocks = {ms: round(SR * ms / 1000) for ms in (10.0, FAST_WAV_BLOCK_MS)}
    poses = {ms: _stream(StreamingGenerator(tiny_model, style), speech, size) for ms, size in blocks.items()}
    small, large = poses.values()
    assert len(small) == len(large) > 60 and blocks[FAST_WAV_BLOCK_MS] == 8533
    np.testing.assert_array_equal(_features(small), _features(large))
    np.testing.assert_array_equal(
        np.stack([p.world_positions for p in small]), np.stack([p.world_positions for p in large])
    )


def test_frames_decoded_together_equal_frames_decoded_one_by_one(tiny_model: PretrainedModel) -> None:
    """`decode_frames` of two blocks of frames of two streams, the second stream paused in the second block, gives
    the Poses of `decode_streams` called frame by frame, bit for bit, the held ones (the last pose before the pause)
    included."""
    rng = np.random.default_rng(4)
    frames, streams = 12, 2
    outputs = (0.5 * rng.standard_normal((frames, streams, tiny_model.layout.dim))).astype(np.float32)
    levels = rng.uniform(-60.0, -10.0, (frames, streams)).tolist()
    indices = [[t] * streams for t in range(frames)]

    def pair() -> list[StreamingGenerator]:
        return [StreamingGenerator(tiny_model, _style(tiny_model), seed=seed) for seed in (1, 2)]

    together, alone = pair(), pair()
    blocks, singles = [], []
    for part in (slice(0, 5), slice(5, frames)):
        if part.start:
            together[1].set_paused(True)
            alone[1].set_paused(True)
        blocks += decode_frames(together, indices[part], outputs[part], levels[part])
        singles += [decode_streams(alone, indices[t], outputs[t], levels[t]) for t in range(part.start, part.stop)]
    assert len(blocks) == len(singles) == frames
    for block, single in zip(blocks, singles):
        for ours, theirs in zip(block, single):
            assert (ours.index, ours.audio_level) == (theirs.index, theirs.audio_level)
            for field in ("features", "world_positions", "local_rotations", "root_rotation", "base_position"):
                np.testing.assert_array_equal(getattr(ours, field), getattr(theirs, field))
    np.testing.assert_array_equal(blocks[-1][1].world_positions, blocks[4][1].world_positions)  # held since frame 4
    assert not np.array_equal(blocks[-1][0].world_positions, blocks[4][0].world_positions)


def test_a_pause_is_held_alike_live_and_offline(tiny_model: PretrainedModel, speech: np.ndarray) -> None:
    audio = np.concatenate([speech[: 2 * SR], np.zeros(int(1.5 * SR), dtype=speech.dtype), speech[2 * SR :]])
    style = _style(tiny_model)
    offline = generate_features(tiny_model, audio, tiny_model.style_embedding(style))
    generator = StreamingGenerator(tiny_model, style)
    weights = []
    for start in range(0, audio.shape[0], 533):
        for _ in generator.push(audio[start : start + 533]):
            weights.append(generator.hold_weight)
    assert max(weights) == 1.0 and weights[30] == 0.0  # held in the silence, not in the speech before it
    generator.reset()
    live = _features(_stream(generator, audio, 533))
    torch.testing.assert_close(torch.from_numpy(live), torch.from_numpy(offline), atol=1e-4, rtol=1e-5)


def test_causal_end_to_end(tiny_model: PretrainedModel, speech: np.ndarray) -> None:
    cut = int(2.0 * SR)
    perturbed = speech.copy()
    perturbed[cut:] = np.random.default_rng(0).normal(scale=0.3, size=speech.shape[0] - cut).astype(np.float32)
    style = _style(tiny_model)
    clean = _stream(StreamingGenerator(tiny_model, style), speech, 533)
    noisy = _stream(StreamingGenerator(tiny_model, style), perturbed, 533)
    before = [k for k, p in enumerate(clean) if p.time < 2.0 - 1 / 80]
    after = [k for k, p in enumerate(clean) if p.time > 2.1]
    np.testing.assert_array_equal(_features([clean[k] for k in before]), _features([noisy[k] for k in before]))
    np.testing.assert_array_equal([clean[k].audio_level for k in before], [noisy[k].audio_level for k in before])
    assert not np.allclose(_features([clean[k] for k in after]), _features([noisy[k] for k in after]))


def test_deterministic_for_a_seed_and_vary_differs(
    tiny_model: PretrainedModel, speech: np.ndarray, synth_take: Path
) -> None:
    style, clip = str(synth_take / f"{TAKE}.bvh"), speech[: SR * 2]

    def run(seed: int) -> np.ndarray:
        generator = StreamingGenerator(tiny_model, style)
        generator.vary(seed, temperature=1.0)
        return _features(_stream(generator, clip, 1000))

    first, again, other = run(1), run(1), run(2)
    np.testing.assert_array_equal(first, again)
    assert np.abs(first - other).max() > 1e-3
    sampled = StreamingGenerator(tiny_model, style, seed=4, temperature=1.0)
    np.testing.assert_array_equal(sampled.current_embedding, tiny_model.style_embedding(style, seed=4, temperature=1.0))


def test_the_seed_draws_the_choices_offline_and_live_alike(tiny_model: PretrainedModel, speech: np.ndarray) -> None:
    style = _style(tiny_model)
    embedding = tiny_model.style_embedding(style)
    assert tiny_model.choice_schedule(0) is not None  # the default config has a choice latent
    live = {seed: _features(_stream(StreamingGenerator(tiny_model, style, seed=seed), speech, 700)) for seed in (5, 6)}
    offline = generate_features(tiny_model, speech, embedding, seed=5)
    torch.testing.assert_close(torch.from_numpy(live[5]), torch.from_numpy(offline), atol=1e-4, rtol=1e-5)
    assert np.abs(live[5] - live[6]).max() > 1e-3  # another seed, other choices
    np.testing.assert_array_equal(
        live[5], _features(_stream(StreamingGenerator(tiny_model, style, seed=5), speech, 3000))
    )
    generator = StreamingGenerator(tiny_model, style, seed=5)
    _stream(generator, speech[:SR], 1000)
    generator.reset()  # a reset stream draws the same choices again
    np.testing.assert_array_equal(_features(_stream(generator, speech, 700)), live[5])


@pytest.fixture
def other_style(tiny_model: PretrainedModel) -> Iterator[str]:
    """A second named style, for as long as one test runs (the tiny model was trained on one take)."""
    old_mu, old_logvar = tiny_model.styles[_style(tiny_model)]
    tiny_model.styles["other"] = (old_mu + np.linspace(-1.0, 1.0, old_mu.shape[0], dtype=np.float32), old_logvar)
    yield "other"
    del tiny_model.styles["other"]


def test_crossfade_moves_monotonically_over_exactly_n_frames(
    tiny_model: PretrainedModel, speech: np.ndarray, other_style: str
) -> None:
    style = _style(tiny_model)
    old = tiny_model.style_embedding(style)
    generator = StreamingGenerator(tiny_model, style, crossfade_frames=15)
    assert len(generator.push(speech[: samples_needed(29)])) == 30
    generator.set_style(other_style)
    new = tiny_model.style_embedding(other_style)
    fractions, labels = [], []
    for k in range(30, 55):  # push exactly the audio each next frame needs: one pose per push
        (pose,) = generator.push(speech[samples_needed(k - 1) : samples_needed(k)])
        done = (generator.current_embedding - old) / (new - old)
        np.testing.assert_allclose(done, done[0], rtol=1e-4, atol=1e-5)  # on the straight line old -> new
        fractions.append(float(done[0]))
        labels.append(pose.style)
    assert fractions[:15] == pytest.approx([(k + 1) / 15 for k in range(15)])
    assert all(f == 1.0 for f in fractions[14:])
    np.testing.assert_array_equal(generator.current_embedding, new)
    assert set(labels) == {other_style}


def test_restyle_changes_the_motion_and_unknown_style_is_an_error(
    tiny_model: PretrainedModel, speech: np.ndarray, other_style: str
) -> None:
    style = _style(tiny_model)
    plain = StreamingGenerator(tiny_model, style)
    faded = StreamingGenerator(tiny_model, style)
    with pytest.raises(GesturecastError, match="unknown style"):
        faded.set_style("no-such-style")
    faded.set_style(style, blend=[(style, 0.5)], frames=0)  # same style: embedding unchanged
    np.testing.assert_allclose(
        _features(_stream(plain, speech[:SR], 800)), _features(_stream(faded, speech[:SR], 800)), atol=1e-5
    )
    faded.set_style(other_style, frames=5)
    assert (
        np.abs(_features(_stream(plain, speech[SR:], 800)) - _features(_stream(faded, speech[SR:], 800))).max() > 1e-3
    )


def test_root_modes_on_a_long_run(tiny_model: PretrainedModel, speech: np.ndarray) -> None:
    looped = np.tile(speech, int(np.ceil(60 * SR / speech.shape[0])))[: 60 * SR]
    runs = {}
    for mode, seconds in (("free", 60), ("anchored", 60), ("locked", 10)):
        generator = StreamingGenerator(tiny_model, _style(tiny_model), root_mode=mode)
        poses = _stream(generator, looped[: seconds * SR], 4096)
        runs[mode] = (np.stack([p.root_position for p in poses]), np.stack([p.root_rotation for p in poses]))
    reach = {mode: np.linalg.norm(position, axis=1).max() for mode, (position, _) in runs.items()}
    assert reach["anchored"] <= generator.anchor_radius == pytest.approx(50.0)  # 0.5 m in centimetres
    assert reach["free"] > 2 * reach["anchored"]
    yaw = {mode: np.unwrap(2.0 * np.arctan2(rotation[:, 2], rotation[:, 0])) for mode, (_, rotation) in runs.items()}
    assert abs(yaw["free"][-1]) > np.radians(5.0)  # the free root really turns ...
    assert abs(yaw["anchored"][-1]) < 0.2 * abs(yaw["free"][-1])  # ... while anchored keeps facing its start
    assert np.all(runs["locked"][0] == 0.0)
    np.testing.assert_array_equal(runs["locked"][1], np.tile([1.0, 0.0, 0.0, 0.0], (runs["locked"][1].shape[0], 1)))


def test_base_is_joint_0_in_the_root_frame(tiny_model: PretrainedModel, speech: np.ndarray) -> None:
    looped = np.tile(speech, int(np.ceil(60 * SR / speech.shape[0])))[: 60 * SR]
    poses = _stream(StreamingGenerator(tiny_model, _style(tiny_model), root_mode="free"), looped, 4096)
    turned = [p for p in poses if abs(p.root_rotation[2]) > 1e-4 and np.linalg.norm(p.root_position) > 1.0]
    assert turned  # the root really turns and moves, so the check below is not trivial
    for pose in turned[:: max(1, len(turned) // 20)]:
        inverse = quat_inv(pose.root_rotation)
        np.testing.assert_allclose(pose.base_rotation, quat_mul(inverse, pose.local_rotations[0]), atol=1e-9)
        np.testing.assert_allclose(
            pose.base_position, quat_apply(inverse, pose.local_positions[0] - pose.root_position), atol=1e-9
        )


def test_pause_holds_the_pose_while_time_runs(tiny_model: PretrainedModel, speech: np.ndarray) -> None:
    generator = StreamingGenerator(tiny_model, _style(tiny_model))
    held = generator.push(speech[:SR])[-1]
    generator.set_paused(True)
    paused = generator.push(speech[SR : 2 * SR])
    assert generator.paused and [p.index for p in paused] == list(range(held.index + 1, held.index + 1 + len(paused)))
    for pose in paused:
        np.testing.assert_array_equal(pose.world_positions, held.world_positions)
        np.testing.assert_array_equal(pose.features, held.features)
    assert paused[-1].time == pytest.approx(paused[-1].index / 30.0)
    assert len({p.audio_level for p in paused}) > 1  # the level still follows the audio
    generator.set_paused(False)
    resumed = generator.push(speech[2 * SR : 3 * SR])
    assert np.abs(resumed[-1].features - held.features).max() > 1e-6


def test_reset_restores_the_initial_state(tiny_model: PretrainedModel, speech: np.ndarray) -> None:
    generator = StreamingGenerator(tiny_model, _style(tiny_model), seed=3, temperature=0.5)
    start = generator.current_embedding
    first = _features(_stream(generator, speech[:SR], 700))
    generator.vary(9)
    generator.set_paused(True)
    generator.push(speech[SR : 2 * SR])
    generator.reset()
    assert not generator.paused
    np.testing.assert_array_equal(generator.current_embedding, start)
    again = _stream(generator, speech[:SR], 700)
    assert again[0].index == 0
    np.testing.assert_array_equal(_features(again), first)


def test_pose_arrays_are_read_only_and_shapes(tiny_model: PretrainedModel, speech: np.ndarray) -> None:
    pose = StreamingGenerator(tiny_model, _style(tiny_model)).push(speech[:4000])[-1]
    joints = tiny_model.skeleton.num_joints
    assert pose.local_rotations.shape == pose.world_rotations.shape == (joints, 4)
    assert pose.local_positions.shape == pose.world_positions.shape == (joints, 3)
    assert pose.features.shape == (tiny_model.layout.dim,)
    with pytest.raises(ValueError):
        pose.world_positions[0, 0] = 1.0


def test_bad_arguments(tiny_model: PretrainedModel) -> None:
    with pytest.raises(GesturecastError, match="root mode"):
        StreamingGenerator(tiny_model, _style(tiny_model), root_mode="floating")
    with pytest.raises(GesturecastError, match="crossfade"):
        StreamingGenerator(tiny_model, _style(tiny_model), crossfade_frames=-1)
    with pytest.raises(GesturecastError, match="mono"):
        StreamingGenerator(tiny_model, _style(tiny_model)).push(np.zeros((100, 2), np.float32))


def test_the_choice_prior_follows_a_style_switch() -> None:
    model = PretrainedModel.load("default")  # its prior differs between named styles
    generator = StreamingGenerator(model, "neutral")
    latent_dim = model.style_embedding("neutral").shape[0]

    def expected(style: str) -> np.ndarray:
        """The torch model's choice latent for this style and the stream's current noise."""
        noise = torch.from_numpy(generator._choices.noise)
        with torch.no_grad():
            return model.model.choice_latent(torch.from_numpy(model.style_embedding(style)), noise).numpy()

    np.testing.assert_allclose(generator.current_condition[latent_dim:], expected("neutral"), rtol=1e-5, atol=1e-6)
    generator.set_style("tired", frames=0)
    generator.advance_style()
    np.testing.assert_allclose(generator.current_condition[latent_dim:], expected("tired"), rtol=1e-5, atol=1e-6)
    assert not np.allclose(expected("tired"), expected("neutral"))


def test_a_bvh_exemplar_streams_with_its_own_choice_prior(
    tiny_model: PretrainedModel, speech: np.ndarray, synth_take: Path
) -> None:
    """A stream styled by a clip, from the start or switched to it before the first frame, steps with the prior fitted
    to the clip's choices, as `generate` does; with the embedding's learned prior it would move otherwise."""
    style = str(synth_take / f"{TAKE}.bvh")
    embedding = tiny_model.style_embedding(style)
    prior = tiny_model.choice_prior(style, embedding)
    assert np.abs(prior[0] - tiny_model.numpy_model.choice_prior_of(embedding)[0]).max() > 1e-3
    clip = speech[: SR * 3]
    offline = generate_features(tiny_model, clip, embedding, seed=2, prior=prior)
    live = _features(_stream(StreamingGenerator(tiny_model, style, seed=2), clip, 700))
    torch.testing.assert_close(torch.from_numpy(live), torch.from_numpy(offline), atol=1e-4, rtol=1e-5)
    switched = StreamingGenerator(tiny_model, _style(tiny_model), seed=2)
    switched.set_style(style, frames=0)
    np.testing.assert_allclose(_features(_stream(switched, clip, 700)), live, atol=1e-5)
    learned = generate_features(tiny_model, clip, embedding, seed=2)
    assert np.abs(learned - offline).max() > 1e-3
