"""The hand-written ONNX protobuf writer: what it writes parses with the `onnx` package into the graph it was given
(nodes, domains, initializers bit for bit, named and fixed dimensions), passes onnx's checker, and runs in
onnxruntime."""

from __future__ import annotations

import numpy as np
import onnx
import onnxruntime
from onnx import numpy_helper

from gesturecast.model.inference.onnx_proto import IR_VERSION, Node, Value, model_bytes


def _affine_model(weight: np.ndarray, bias: np.ndarray) -> bytes:
    """y = x @ weight + bias and z its copy, in standard operators."""
    return model_bytes(
        [Node("MatMul", ["x", "w"], ["xw"]), Node("Add", ["xw", "b"], ["y"]), Node("Identity", ["y"], ["z"])],
        {"w": weight, "b": bias},
        [Value("x", np.float32, ["batch", weight.shape[0]])],
        [Value("y", np.float32, ["batch", weight.shape[1]]), Value("z", np.float32, ["batch", weight.shape[1]])],
        {"": 17},
    )


def test_a_written_model_parses_into_the_graph_it_was_given() -> None:
    rng = np.random.default_rng(0)
    weight, bias = rng.standard_normal((300, 70)).astype(np.float32), rng.standard_normal(70).astype(np.float32)
    levels = rng.integers(-128, 128, (5, 3)).astype(np.int8)
    raw = model_bytes(
        [Node("DynamicQuantizeMatMul", ["x", "w", "s", "z", "b"], ["y"], "com.microsoft")],
        {"w": weight, "b": bias, "q": levels, "s": np.asarray(np.float32(0.5)), "u": np.arange(3, dtype=np.uint8)},
        [Value("x", np.float32, ["batch", 300])],
        [Value("y", np.float32, ["batch", 70])],
        {"": 17, "com.microsoft": 1},
    )
    model = onnx.load_from_string(raw)
    assert model.ir_version == IR_VERSION
    assert {(o.domain, o.version) for o in model.opset_import} == {("", 17), ("com.microsoft", 1)}
    (node,) = model.graph.node
    assert (node.op_type, node.domain, list(node.input), list(node.output)) == (
        "DynamicQuantizeMatMul",
        "com.microsoft",
        ["x", "w", "s", "z", "b"],
        ["y"],
    )
    arrays = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    for name, expected in (("w", weight), ("b", bias), ("q", levels), ("u", np.arange(3, dtype=np.uint8))):
        assert arrays[name].dtype == expected.dtype and arrays[name].shape == expected.shape
        np.testing.assert_array_equal(arrays[name], expected)
    assert arrays["s"].shape == () and arrays["s"] == np.float32(0.5)
    (given,) = model.graph.input
    dims = given.type.tensor_type.shape.dim
    assert given.type.tensor_type.elem_type == onnx.TensorProto.FLOAT
    assert (dims[0].dim_param, dims[1].dim_value) == ("batch", 300)


def test_a_standard_graph_passes_the_checker_and_runs() -> None:
    rng = np.random.default_rng(1)
    weight, bias = rng.standard_normal((40, 6)).astype(np.float32), rng.standard_normal(6).astype(np.float32)
    raw = _affine_model(weight, bias)
    onnx.checker.check_model(onnx.load_from_string(raw), full_check=True)
    session = onnxruntime.InferenceSession(raw, providers=["CPUExecutionProvider"])
    x = rng.standard_normal((3, 40)).astype(np.float32)
    y, z = session.run(None, {"x": x})
    np.testing.assert_allclose(y, x @ weight + bias, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(z, y)
