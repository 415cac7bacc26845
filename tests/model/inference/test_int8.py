"""int8 dynamic quantisation of the generator: torch's (structure, accuracy against fp32 over 60 s of real speech,
offline and streaming) and the live numpy step's with onnxruntime's int8 products (its weights quantised as torch's,
its products exact for its quantised operands, its stream as close to fp32), and the `--precision int8` and
`--backend torch` options of `gesturecast stream`."""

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
from gesturecast.model.inference.int8_step import Int8Products, Int8StepModel, quantize_weight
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


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_int8_streaming_matches_fp32_streaming(model, speech, backend):
    audio = speech[: 10 * 16000]
    style = next(iter(model.styles))

    def stream(backend):
        generator = StreamingGenerator(model, style, root_mode="locked", backend=backend)
        poses = [p for i in range(0, audio.shape[0], 1600) for p in generator.push(audio[i : i + 1600])]
        return np.stack([p.world_positions for p in poses])

    fp32 = stream(None)
    int8 = stream(make_step_backend(model, backend, "int8"))
    assert fp32.shape == int8.shape and fp32.shape[0] >= 300
    error = np.linalg.norm(fp32 - int8, axis=-1)
    assert 0.0 < error.mean() < INT8_MAE_CM


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_int8_batched_step_is_close_per_stream(model, backend):
    """Batched int8 quantises activations per batch, so rows influence each other slightly: still close."""
    quantized = make_step_backend(model, backend, "int8")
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
    with pytest.raises(GesturecastError, match="the onnx backend runs fp32"):
        make_step_backend(model, "onnx", "int8")
    assert isinstance(make_step_backend(model, None, "int8"), Int8StepModel)  # int8 alone: numpy with int8 products
    assert isinstance(make_step_backend(model, "torch", "int8"), TorchStepBackend)


def test_weights_are_quantised_as_torch_quantises_them():
    """Per tensor, symmetric, max|w| / 127.5, rounded half to even: torch's default dynamic weight observer and
    quantize_per_tensor give the same int8 values and scale, the largest magnitude on both signs included."""
    from torch.ao.quantization import default_dynamic_qconfig

    rng = np.random.default_rng(2)
    for weight in (rng.normal(0.0, 0.05, (48, 40)), rng.uniform(-0.1, 0.1, (40, 48))):
        weight = weight.astype(np.float32)
        weight[0, 0], weight[1, 1] = np.abs(weight).max() * 1.5, -np.abs(weight).max() * 1.5
        observer = default_dynamic_qconfig.weight()
        observer(torch.from_numpy(weight))
        scale, zero_point = observer.calculate_qparams()
        theirs = torch.quantize_per_tensor(torch.from_numpy(weight), float(scale), int(zero_point), torch.qint8)
        ours, our_scale = quantize_weight(weight)
        assert our_scale == np.float32(scale) and int(zero_point) == 0
        np.testing.assert_array_equal(ours, theirs.int_repr().numpy())
        assert ours.min() == -127 and ours.max() == 127  # both ends land on 127


def _uint8_product(x: np.ndarray, weight: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """x @ W + b with x quantised to uint8 over its range (with zero) and W by `quantize_weight`, in float64: what a
    dynamic int8 product computes when nothing in it saturates."""
    low, high = min(float(x.min()), 0.0), max(float(x.max()), 0.0)
    x_scale = np.float32((high - low) / 255.0)
    x_zero = np.clip(np.round(-low / x_scale), 0, 255)
    x_q = np.clip(np.round(x / x_scale) + x_zero, 0, 255)
    w_q, w_scale = quantize_weight(weight)
    return ((x_q - x_zero) @ w_q.astype(np.float64)) * float(x_scale) * float(w_scale) + bias


def test_int8_products_are_exact_for_their_quantised_operands():
    """onnxruntime's products equal the quantised operands' exact product (to float32 rounding), for weights spread
    evenly up to the scale's ends as a fresh network's are: int8 weights by uint8 activations in onnxruntime's AVX2
    kernel saturate 16-bit pair sums there, which this catches (an error of 68 % of a product's mean size then)."""
    rng = np.random.default_rng(3)
    weights = [
        (rng.uniform(-0.05, 0.05, (430, 768)), rng.uniform(-0.1, 0.1, 768)),
        (rng.uniform(-0.05, 0.05, (256, 96)), np.zeros(96)),
    ]
    weights = [(w.astype(np.float32), b.astype(np.float32)) for w, b in weights]
    products = Int8Products(weights)
    xs = [
        rng.uniform(-0.3, 0.4, (2, 430)).astype(np.float32),
        np.tanh(rng.normal(0.0, 1.0, (2, 256))).astype(np.float32),
    ]
    for x, (weight, bias), ours in zip(xs, weights, products(*xs)):
        exact = _uint8_product(x, weight, bias)
        assert ours.shape == exact.shape and ours.dtype == np.float32
        assert np.abs(ours - exact).max() <= 1e-4 * np.abs(exact).mean()
        assert np.abs(ours - x @ weight - bias).mean() > 1e-4 * np.abs(exact).mean()  # really quantised


def test_the_live_int8_step_stays_as_close_to_fp32_as_torchs_int8(model):
    """The numpy step with onnxruntime's int8 products, on numpy state, for a batch of two over 100 frames with a
    restyle: within torch's int8 GestureModel's distance from fp32 (its activations use 8 bits where torch's use
    7), and not fp32 itself."""
    live, torch_int8, fp32 = (
        Int8StepModel(model.numpy_model),
        TorchStepBackend(quantize_model(model.model)),
        model.numpy_model,
    )
    frames = np.random.default_rng(1).standard_normal((100, 2, 81)).astype(np.float32)
    styles = [model.style_embedding(name) for name in list(model.styles)[:2]]
    backends = (fp32, live, torch_int8)
    states = [backend.init_state(2, styles[0], model.initial_pose()) for backend in backends]
    assert isinstance(states[1].generator.hidden, np.ndarray)
    distances = []
    for t, frame in enumerate(frames):
        if t == 50:
            states = [b.restyle(s, styles[-1]) for b, s in zip(backends, states)]
        plain, ours, theirs = (b.step(frame, s)[0] for b, s in zip(backends, states))
        distances.append((np.abs(ours - plain).mean(), np.abs(theirs - plain).mean()))
    ours, theirs = np.mean(distances, axis=0)
    assert 0.0 < ours <= 1.1 * theirs, (ours, theirs)


@pytest.mark.parametrize(
    "flags", [["--precision", "int8"], ["--backend", "torch"], ["--backend", "torch", "--precision", "int8"]]
)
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
