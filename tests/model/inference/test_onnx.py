"""ONNX export of the streaming step, the onnxruntime backend, and the `gesturecast bench --quick` smoke test."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import torch

pytest.importorskip("onnx", reason='onnx is not installed (the dev extras install it: pip install -e ".[dev]")')
pytest.importorskip(
    "onnxruntime", reason='onnxruntime is not installed (the dev extras install it: pip install -e ".[dev]")'
)

import onnx  # noqa: E402

from gesturecast.model.core.errors import GesturecastError, InputFileError  # noqa: E402
from gesturecast.model.features.motion_decoding import features_to_world  # noqa: E402
from gesturecast.model.features.speech_features import SpeechFeatureConfig, speech_features  # noqa: E402
from gesturecast.model.geometry.bvh import read_bvh  # noqa: E402
from gesturecast.model.inference.backends import make_step_backend  # noqa: E402
from gesturecast.model.inference.onnx_export import (  # noqa: E402
    INPUT_NAMES,
    OUTPUT_NAMES,
    StepGraph,
    export_step_bytes,
    state_shapes,
)
from gesturecast.model.inference.onnx_runtime import OnnxStepBackend  # noqa: E402
from gesturecast.model.inference.pretrained import PretrainedModel  # noqa: E402
from gesturecast.model.inference.torch_step import TorchStepBackend  # noqa: E402
from gesturecast.stream.cli import main  # noqa: E402
from gesturecast.stream.tools.bench.batching import BATCHES  # noqa: E402
from gesturecast.stream.tools.bench.frame_costs import COMPONENTS  # noqa: E402
from gesturecast.stream.tools.bench.run import VARIANTS  # noqa: E402
from gesturecast.stream.tools.bench.targets import target_checks  # noqa: E402
from helpers.data import real_speech  # noqa: E402

#: ONNX vs torch step, normalised pose features, over 300 frames.
STEP_PARITY = 1e-4
#: Documented bound (docs/performance.md): joint-position MAE of the onnx stream vs the torch one, cm.
STREAM_MAE_CM = 0.5


@pytest.fixture(scope="module")
def model(trained_run) -> PretrainedModel:
    torch.set_num_threads(1)
    return PretrainedModel.load(trained_run / "model.pt")


@pytest.fixture(scope="module")
def exported(model, trained_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("onnx") / "step.onnx"
    assert main(["export-onnx", "--model", str(trained_run / "model.pt"), "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def speech() -> np.ndarray:
    """60 s of real speech (the ARCTIC sentences in turn with pauses, after 2.5 s of silence)."""
    return real_speech(60.0, lead=2.5)


def test_export_has_documented_names_dynamic_batch_and_metadata(exported, model):
    proto = onnx.load(str(exported))
    onnx.checker.check_model(proto)
    assert tuple(i.name for i in proto.graph.input) == INPUT_NAMES
    assert tuple(o.name for o in proto.graph.output) == OUTPUT_NAMES
    batch_dims = {i.name: [d.dim_param for d in i.type.tensor_type.shape.dim] for i in proto.graph.input}
    assert batch_dims["audio"][0] == "batch" and batch_dims["hidden"][1] == "batch"
    shapes = state_shapes(model.model, 1)
    for output in proto.graph.output:  # every output has a fully known shape: batch x static sizes
        dims = [d.dim_param or d.dim_value for d in output.type.tensor_type.shape.dim]
        want = shapes["prev_pose" if output.name == "pose" else output.name.removesuffix("_out")]
        batch_axis = 1 if output.name.startswith("hidden") else 0
        assert dims == ["batch" if axis == batch_axis else size for axis, size in enumerate(want)]
    meta = {p.key: json.loads(p.value) for p in proto.metadata_props}
    assert meta["gesturecast.fps"] == model.fps
    assert meta["gesturecast.layout"] == model.layout.to_dict()
    assert meta["gesturecast.motion_norm"]["mean"] == pytest.approx(model.motion_norm.mean.tolist())
    assert set(meta["gesturecast.styles"]) == set(model.styles)
    assert meta["gesturecast.rest_pose"] == pytest.approx(model.initial_pose().tolist())  # the first prev_pose


def test_onnx_step_matches_the_torch_step_over_300_frames(exported, model, speech):
    feats = model.audio_features(speech_features(speech[: 11 * 16000], SpeechFeatureConfig(fps=int(model.fps))))[:300]
    assert feats.shape[0] == 300
    embedding = model.style_embedding(next(iter(model.styles)))
    backend, reference = OnnxStepBackend(exported), TorchStepBackend(model.model)
    onnx_state = backend.init_state(1, embedding, model.initial_pose())
    torch_state = reference.init_state(1, embedding, model.initial_pose())
    worst = 0.0
    for t in range(300):
        got, _ = backend.step(feats[t : t + 1], onnx_state)
        want, _ = reference.step(feats[t : t + 1], torch_state)
        worst = max(worst, float(np.abs(got - want).max()))
    assert worst <= STEP_PARITY
    hidden = torch_state.generator.hidden.numpy()
    np.testing.assert_allclose(onnx_state.feeds["hidden"], hidden, atol=STEP_PARITY)
    assert float(np.abs(hidden).max()) > 1e-3  # the state really moved


def test_batched_onnx_rows_are_independent_streams(exported, model):
    backend = OnnxStepBackend(exported)
    rng = np.random.default_rng(1)
    styles = rng.standard_normal((3, 64)).astype(np.float32)
    frames = rng.standard_normal((20, 3, 81)).astype(np.float32)
    batch = backend.init_state(3, styles, model.initial_pose())
    single = backend.init_state(1, styles[1], model.initial_pose())
    for frame in frames:
        together, _ = backend.step(frame, batch)
        alone, _ = backend.step(frame[1:2], single)
    np.testing.assert_allclose(together[1:2], alone, atol=1e-5, rtol=0.0)
    assert not np.allclose(together[0], together[1])


def test_step_graph_in_torch_equals_the_ring_buffer_step(model):
    """The export's shift windows and written-out GRU compute what GestureModel.step computes."""
    graph = StepGraph(model.model)
    shapes = state_shapes(model.model, 2)
    torch.manual_seed(2)
    style = torch.randn(2, 64)
    rest = torch.from_numpy(model.initial_pose())
    state = model.model.init_state(2, style, rest)
    inputs = {name: torch.zeros(shape) for name, shape in shapes.items()}
    inputs["style"] = model.model.generator.condition(style)  # the graph's input: the style and the choice latent
    inputs["prev_pose"] = rest.expand(2, -1).clone()  # the rest pose, as init_state starts
    with torch.no_grad():
        for _ in range(40):
            inputs["audio"] = torch.randn(2, 81)
            pose, hist_1, hist_2, hidden = graph(*(inputs[name] for name in INPUT_NAMES))
            want, _ = model.model.step(inputs["audio"], state)
            torch.testing.assert_close(pose, want, atol=1e-5, rtol=1e-5)
            inputs.update(speech_hist_1=hist_1, speech_hist_2=hist_2, hidden=hidden, prev_pose=pose)


def test_onnx_stays_within_the_bound_of_torch_over_60s(exported, model, speech):
    """Step both backends over 60 s of real speech; compare joint positions (world, root integrated)."""
    feats = model.audio_features(speech_features(speech, SpeechFeatureConfig(fps=int(model.fps))))
    assert feats.shape[0] >= 1800
    embedding = model.style_embedding(next(iter(model.styles)))
    outputs = {}
    for name, backend in (("torch", TorchStepBackend(model.model)), ("onnx", OnnxStepBackend(exported))):
        state = backend.init_state(1, embedding, model.initial_pose())
        steps = [backend.step(feats[t : t + 1], state)[0][0] for t in range(feats.shape[0])]
        features = model.motion_norm.invert(np.stack(steps).astype(np.float64))
        outputs[name] = features_to_world(features, model.layout, model.skeleton, model.fps)[1]
    error = np.linalg.norm(outputs["torch"] - outputs["onnx"], axis=-1)
    assert error.mean() < STREAM_MAE_CM
    assert error.max() < 1e-2  # fp32 both: the difference is summation order only


def test_exporting_leaves_the_torch_model_as_it_was(model):
    """torch.onnx.export re-applies the wrapper's train/eval mode to every sub-module afterwards."""
    frame = torch.randn(1, 81)
    embedding = torch.from_numpy(model.style_embedding(next(iter(model.styles))))

    def step() -> torch.Tensor:
        with torch.no_grad():
            state = model.model.init_state(1, embedding, torch.from_numpy(model.initial_pose()))
            return model.model.step(frame, state)[0]

    before = step()
    make_step_backend(model, "onnx")
    assert not any(module.training for module in model.model.modules())
    torch.testing.assert_close(step(), before, atol=0.0, rtol=0.0)


def test_exporting_warns_of_nothing(model):
    """A user's export-onnx prints no tracer warnings (a shape test in the traced graph made one)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        export_step_bytes(model)
    assert model.model.generator.choice_dim > 0  # the graph's style input is the full condition
    assert [str(w.message)[:80] for w in caught] == []


def test_onnx_backend_errors_are_clear(model, tmp_path):
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not an onnx file")
    with pytest.raises(InputFileError, match="bad.onnx"):
        OnnxStepBackend(bad)
    with pytest.raises(GesturecastError, match="int8"):
        make_step_backend(model, "onnx", "int8")


def test_stream_cli_runs_with_the_onnx_backend(trained_run, data_dir, tmp_path):
    out = tmp_path / "onnx.bvh"
    code = main(
        [
            "stream",
            "--model",
            str(trained_run / "model.pt"),
            "--wav",
            str(data_dir / "speech" / "arctic_a0007.wav"),
            "--fast",
            "--backend",
            "onnx",
            "--record",
            str(out),
            "--duration",
            "2",
        ]
    )
    assert code == 0
    motion = read_bvh(out)
    assert motion.num_frames >= 60 and np.isfinite(motion.positions).all()


def _check_cost(entry) -> None:
    assert entry["n"] >= 1 and 0.0 < entry["min_ms"] <= entry["p50_ms"] <= entry["p99_ms"]


def test_bench_quick_writes_every_figure(tmp_path, capsys):
    """A smoke test of `gesturecast bench --quick` (no timing is asserted)."""
    out = tmp_path / "bench.json"
    assert main(["bench", "--config", "small", "--quick", "--json", str(out)]) == 0
    assert "random (untrained)" in capsys.readouterr().out
    report = json.loads(out.read_text())
    assert report["model"]["weights"] == "random (untrained)" and report["skipped"] == {}
    for name in VARIANTS:
        frame = report["frame"][name]
        for part in ("audio_features", "model_step", "decode", "retarget", "publish"):
            _check_cost(frame["components"][part])
        split = frame["components"]["generator"]
        assert (split is None) == (name == "onnx")
        _check_cost(frame["frame"])
        assert frame["real_time_factor"] > 0
        batched = report["batched"][name]
        assert set(batched["steps"]) == {str(b) for b in BATCHES}
        for cost in batched["steps"].values():
            _check_cost(cost)
        for key in (
            "streams_at_30fps",
            "streams_at_30fps_with_per_stream_work",
            "streams_at_30fps_with_batched_decode",
        ):
            assert batched[key] in (0, *BATCHES)
        launch = report["launch"][name]
        assert 0 < launch["first_pose_s"] and launch["rss_mb"] > 50
    assert set(report["frame"]["fp32"]["components"]) == set(COMPONENTS)
    assert set(report["batched_decode"]) == {str(b) for b in BATCHES}
    for cost in report["batched_decode"].values():
        _check_cost(cost)
    for name in ("fp32", "int8"):
        assert report["offline"][name]["x_real_time"] > 0
    for name in ("numpy", "fp32", "int8"):
        avatars = report["avatars"][name]  # whole frames of B avatars through BatchedGenerator + publishers
        assert set(avatars["frames"]) == {str(b) for b in BATCHES} and avatars["streams_at_30fps"] in (0, *BATCHES)
        for cost in avatars["frames"].values():
            _check_cost(cost)
    assert set(report["avatars"]) == {"numpy", "fp32", "int8"}
    assert report["process"]["peak_rss_mb"] >= report["process"]["rss_mb"] > 0
    checks = report["targets"]["checks"]
    assert report["targets"]["applies"] is False
    assert set(checks) == {
        "generator_p50_ms_fp32_numpy",
        "generator_p50_ms_fp32",
        "generator_p50_ms_int8",
        "frame_p99_ms_fp32_numpy",
        "frame_p99_ms_fp32",
        "frame_p99_ms_fp32_onnx",
        "streams_int8",
        "streams_fp32_numpy",
        "streams_fp32",
        "offline_x_real_time",
    }
    assert len(report["load_average_start"]) == len(report["load_average_end"]) == 3


def test_the_default_model_is_held_to_its_own_targets() -> None:
    avatars = {name: {"streams_at_30fps": n} for name, n in (("numpy", 48), ("fp32", 64), ("int8", 100))}
    frame = {
        "numpy": {"frame": {"p99_ms": 1.9}},
        "fp32": {"frame": {"p99_ms": 2.5}},
        "onnx": {"frame": {"p99_ms": 1.8}},
    }
    report = {"model": {"config": "default"}, "frame": frame, "avatars": avatars, "offline": {}}
    targets = target_checks(report)
    assert targets["stated_for"] == "default" and targets["applies"]
    assert targets["checks"]["frame_p99_ms_fp32_numpy"] == {"target": 2.0, "measured": 1.9, "met": True}
    assert targets["checks"]["frame_p99_ms_fp32"] == {"target": 2.0, "measured": 2.5, "met": False}
    assert targets["checks"]["frame_p99_ms_fp32_onnx"] == {"target": 2.0, "measured": 1.8, "met": True}
    assert targets["checks"]["streams_best"] == {"target": 100, "measured": 100, "met": True}
