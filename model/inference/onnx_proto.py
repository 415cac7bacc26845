"""A minimal writer of ONNX model protobufs: the few messages a graph of plain nodes, tensors and typed inputs and
outputs needs, encoded by hand, so a stream can build an onnxruntime session without importing the `onnx` package
(about 0.9 s, most of it protobuf's Python runtime).

Field numbers are those of onnx.proto (ModelProto, GraphProto, NodeProto, TensorProto, ValueInfoProto, TypeProto);
tests/model/inference/test_onnx_proto.py parses what this writes with `onnx` and checks it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: The IR version written (8: onnxruntime 1.14 and later read it; opset 17 needs at least 8).
IR_VERSION = 8
#: TensorProto.DataType of the numpy dtypes a graph may carry.
DATA_TYPES = {np.dtype(np.float32): 1, np.dtype(np.uint8): 2, np.dtype(np.int8): 3, np.dtype(np.int32): 6}

_VARINT, _BYTES = 0, 2


def _varint(value: int) -> bytes:
    """A non-negative integer as a protobuf base-128 varint."""
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def _key(field: int, wire: int) -> bytes:
    return _varint(field << 3 | wire)


def _int_field(field: int, value: int) -> bytes:
    return _key(field, _VARINT) + _varint(value)


def _bytes_field(field: int, value: bytes | str) -> bytes:
    data = value.encode() if isinstance(value, str) else value
    return _key(field, _BYTES) + _varint(len(data)) + data


@dataclass(frozen=True)
class Node:
    """One graph node: an operator of `domain` ("" is the standard one) from inputs to outputs (no attributes)."""

    op_type: str
    inputs: Sequence[str]
    outputs: Sequence[str]
    domain: str = ""


@dataclass(frozen=True)
class Value:
    """A graph input or output: its name, numpy dtype and shape (ints, or strings for dimensions named at run time)."""

    name: str
    dtype: np.dtype
    shape: Sequence[int | str]


def tensor(name: str, array: np.ndarray) -> bytes:
    """A TensorProto of `array` (a dtype of DATA_TYPES) under `name`, its data raw and little-endian."""
    array = np.asarray(array)
    data = array.astype(array.dtype.newbyteorder("<"), copy=False).tobytes(order="C")
    dims = b"".join(_int_field(1, int(d)) for d in array.shape)
    return dims + _int_field(2, DATA_TYPES[array.dtype]) + _bytes_field(8, name) + _bytes_field(9, data)


def _value_info(value: Value) -> bytes:
    """A ValueInfoProto: the name and a tensor type (element type and shape)."""
    dims = b"".join(
        _bytes_field(1, _bytes_field(2, d) if isinstance(d, str) else _int_field(1, d)) for d in value.shape
    )
    tensor_type = _int_field(1, DATA_TYPES[np.dtype(value.dtype)]) + _bytes_field(2, dims)
    return _bytes_field(1, value.name) + _bytes_field(2, _bytes_field(1, tensor_type))


def _node(node: Node, index: int) -> bytes:
    """A NodeProto named after its position in the graph."""
    out = b"".join(_bytes_field(1, name) for name in node.inputs)
    out += b"".join(_bytes_field(2, name) for name in node.outputs)
    out += _bytes_field(3, f"{node.op_type}_{index}") + _bytes_field(4, node.op_type)
    return out + (_bytes_field(7, node.domain) if node.domain else b"")


def model_bytes(
    nodes: Sequence[Node],
    initializers: dict[str, np.ndarray],
    inputs: Sequence[Value],
    outputs: Sequence[Value],
    opsets: dict[str, int],
    name: str = "gesturecast",
) -> bytes:
    """A serialised ModelProto of one graph: `nodes` in order, constant `initializers`, typed `inputs` and
    `outputs`, importing `opsets` (domain -> version; "" is the standard domain)."""
    graph = b"".join(_bytes_field(1, _node(node, k)) for k, node in enumerate(nodes))
    graph += _bytes_field(2, name)
    graph += b"".join(_bytes_field(5, tensor(key, array)) for key, array in initializers.items())
    graph += b"".join(_bytes_field(11, _value_info(value)) for value in inputs)
    graph += b"".join(_bytes_field(12, _value_info(value)) for value in outputs)
    model = _int_field(1, IR_VERSION) + _bytes_field(2, name)
    model += b"".join(_bytes_field(8, _bytes_field(1, domain) + _int_field(2, v)) for domain, v in opsets.items())
    return model + _bytes_field(7, graph)
