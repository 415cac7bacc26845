"""int8 dynamic quantisation of the generator: structure, accuracy against fp32 over 60 s of real speech
(offline and streaming), and the `--precision int8` and `--backend torch` options of `gesturecast stream`."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.motion_decoding import features_to_world
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.inference.backends import make_step_backend
from gesturecast.model.inference.generate import generate_features
from gesturecast.model.inference.int8 import is_quantized, quantize_model
from gesturecast.model.inference.int8_step import Int8StepModel
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.inference.torch_step import TorchStepBackend
from gesturecast.stream.cli import main
from gesturecast.stream.live.streaming_generator import StreamingGenerator
from helpers.data import real_speech

#: Documented bound (docs/performance.md): root-space joint-position MAE of int8 vs fp32, cm.
INT8_MAE_CM = 0.5


@pytest.fixture(scope="module")
def model(trained_run) -> PretrainedModel:
    torch.set_num_threads(1)
    return PretrainedModel.load(trained_run / "model.pt")


@pytest.fixture(scope="module")
def speech() -> np.ndarray:
    """60 s of real speech (the ARCTIC sentences in turn with pauses, after 2.5 s of silence)."""
    return real_speech(60.0, lead=2.5)


def test_only_the_generator_cells_and_output_are_quantized(model):
    quantized = quantize_model(model.model)
    assert is_quantized(quantized) and not is_quantized(model.model)
    generator = quantized.generator
    for cell in generator.cells:
        assert type(cell).__module__.startswith("torch.ao.nn.quantized.dynamic") and type(cell).__name__ == "GRUCell"
    assert is_quantized(generator.out) and type(generator.out).__name__ == "Linear"
    assert not any(is_quantized(film) for film in generator.film) and not is_quantized(quantized.speech_encoder)
    # the original keeps its fp32 weights (quantize_model works on a copy)
    assert model.model.generator.cells[0].weight_ih.dtype == torch.float32


def _root_space_positions(model: PretrainedModel, features: np.ndarray) -> np.ndarray:
    _, positions = features_to_world(features, model.layout, model.skeleton, model.fps, root_space=True)
    return positions


def test_int8_offline_stays_within_the_bound_over_60s(model, speech):
    embedding = model.style_embedding(next(iter(model.styles)))
    fp32 = generate_features(model, speech, embedding)
    int8 = generate_features(dataclasses.replace(model, networks=quantize_model(model.model)), speech, embedding)
    assert fp32.shape == int8.shape and fp32.shape[0] >= 1800  # 60 s at 30 fps
    error = np.linalg.norm(_root_space_positions(model, fp32) - _root_space_positions(model, int8), axis=-1)
    assert error.mean() < INT8_MAE_CM
    assert 0.0 < error.mean()  # really a different computation, not the fp32 model again
    assert np.isfinite(int8).all()


def test_int8_streaming_matches_fp32_streaming(model, speech):
    audio = speech[: 10 * 16000]
    style = next(iter(model.styles))

    def stream(backend):
        generator = StreamingGenerator(model, style, root_mode="locked", backend=backend)
        poses = [p for i in range(0, audio.shape[0], 1600) for p in generator.push(audio[i : i + 1600])]
        return np.stack([p.world_positions for p in poses])

    fp32 = stream(None)
    int8 = stream(make_step_backend(model, "torch", "int8"))
    assert fp32.shape == int8.shape and fp32.shape[0] >= 300
    error = np.linalg.norm(fp32 - int8, axis=-1)
    assert 0.0 < error.mean() < INT8_MAE_CM


def test_int8_batched_step_is_close_per_stream(model):
    """Batched int8 quantises activations per batch, so rows influence each other slightly: still close."""
    quantized = make_step_backend(model, "torch", "int8")
    frames = np.random.default_rng(0).standard_normal((30, 3, 81)).astype(np.float32)
    embedding = model.style_embedding(next(iter(model.styles)))
    batch = quantized.init_state(3, embedding, model.initial_pose())
    singles = [quantized.init_state(1, embedding, model.initial_pose()) for _ in range(3)]
    for frame in frames:
        together, _ = quantized.step(frame, batch)
        alone = np.concatenate([quantized.step(frame[i : i + 1], singles[i])[0] for i in range(3)])
    np.testing.assert_allclose(together, alone, atol=0.05, rtol=0.0)
    assert not np.array_equal(together[0], together[1])


def test_unknown_backend_or_precision_is_a_clear_error(model):
    with pytest.raises(GesturecastError, match="unknown precision"):
        make_step_backend(model, "torch", "int4")
    with pytest.raises(GesturecastError, match="unknown backend"):
        make_step_backend(model, "tensorrt")
    with pytest.raises(GesturecastError, match="int8 runs on the torch backend"):
        make_step_backend(model, "numpy", "int8")
    assert isinstance(make_step_backend(model, None, "int8"), Int8StepModel)  # int8 alone picks torch's kernels


def test_the_live_int8_step_is_the_quantized_torch_models_step(model):
    """The numpy step with torch's int8 cells and output computes what the int8 GestureModel computes, on numpy
    state, for a batch of two over 100 frames with a restyle."""
    live, reference = Int8StepModel(model.numpy_model), TorchStepBackend(quantize_model(model.model))
    frames = np.random.default_rng(1).standard_normal((100, 2, 81)).astype(np.float32)
    styles = [model.style_embedding(name) for name in list(model.styles)[:2]]
    states = [backend.init_state(2, styles[0], model.initial_pose()) for backend in (live, reference)]
    assert isinstance(states[0].generator.hidden, np.ndarray)
    for t, frame in enumerate(frames):
        if t == 50:
            states = [b.restyle(s, styles[-1]) for b, s in zip((live, reference), states)]
        ours, _ = live.step(frame, states[0])
        theirs, _ = reference.step(frame, states[1])
        np.testing.assert_allclose(ours, theirs, atol=1e-4, rtol=0.0)
    fp32 = model.numpy_model
    state = fp32.init_state(2, styles[0], model.initial_pose())
    plain = fp32.step(frames[0], state)[0]
    assert not np.allclose(plain, live.step(frames[0], live.init_state(2, styles[0], model.initial_pose()))[0])


@pytest.mark.parametrize("flags", [["--precision", "int8"], ["--backend", "torch"]])
def test_stream_cli_runs_with_int8_or_the_torch_backend(trained_run, data_dir, tmp_path, flags):
    out = tmp_path / "poses.bvh"
    code = main(
        [
            "stream",
            "--model",
            str(trained_run / "model.pt"),
            "--wav",
            str(data_dir / "speech" / "arctic_a0007.wav"),
            "--fast",
            *flags,
            "--record",
            str(out),
            "--duration",
            "2",
        ]
    )
    assert code == 0
    motion = read_bvh(out)
    assert motion.num_frames >= 60 and np.isfinite(motion.positions).all()
