"""ONNX export of the per-frame streaming step (for onnxruntime, Unity Sentis, Unreal NNE).

The graph is one frame of `GestureModel.step` with every bit of state as an explicit tensor:

inputs   audio         (B, 81)              normalised audio feature frame (speech_features -> audio_norm)
         style         (B, latent + choice) the condition: the style embedding and this frame's choice latent
                                            (FiLM is computed from it inside the graph)
         speech_hist_1 (B, 81, k1 - 1)      the previous k1 - 1 audio frames, oldest first
         speech_hist_2 (B, C, k2 - 1)       the previous k2 - 1 first-convolution activations, oldest first
         hidden        (layers, B, H)       the generator's GRU hiddens
         prev_pose     (B, D)               y_{t-1}, normalised (the rest pose before the first frame)
outputs  pose          (B, D)               y_t, normalised; feed it back as prev_pose
         speech_hist_1_out, speech_hist_2_out, hidden_out: the inputs' next values

A stream starts with all-zero state tensors. The causal convolutions keep shift windows instead of
the torch step's ring buffer (a ring needs a data-dependent index); both compute the same window.
The checkpoint's normalisers, feature layout, skeleton and named styles travel as JSON metadata
(`gesturecast.*` keys), so a consumer can (de)normalise and decode without the checkpoint.
"""

from __future__ import annotations

import io
import json
import warnings
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from gesturecast.model.core.atomic import atomic_write
from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.nets.networks import CausalConv1d, GestureModel

INPUT_NAMES = ("audio", "style", "speech_hist_1", "speech_hist_2", "hidden", "prev_pose")
OUTPUT_NAMES = ("pose", "speech_hist_1_out", "speech_hist_2_out", "hidden_out")
#: The state inputs and the outputs that carry their next value.
STATE_PAIRS = (
    ("speech_hist_1", "speech_hist_1_out"),
    ("speech_hist_2", "speech_hist_2_out"),
    ("hidden", "hidden_out"),
    ("prev_pose", "pose"),
)
OPSET = 17


def _conv_window(conv: CausalConv1d, history: Tensor, x: Tensor) -> tuple[Tensor, Tensor]:
    """Causal conv frame on a shift window: (B, C, k-1) history + (B, C) frame -> (B, C_out), new history."""
    window = torch.cat([history, x[:, :, None]], dim=2)
    weight = conv.conv.weight.reshape(conv.conv.out_channels, -1)
    return F.linear(window.reshape(x.shape[0], -1), weight, conv.conv.bias), window[:, :, 1:]


def _gru_cell(cell: nn.GRUCell, x: Tensor, h: Tensor) -> Tensor:
    """nn.GRUCell written out with two matmuls (exports to plain MatMul/Sigmoid/Tanh in any opset)."""
    gi = F.linear(x, cell.weight_ih, cell.bias_ih).chunk(3, dim=-1)
    gh = F.linear(h, cell.weight_hh, cell.bias_hh).chunk(3, dim=-1)
    reset = torch.sigmoid(gi[0] + gh[0])
    update = torch.sigmoid(gi[1] + gh[1])
    new = torch.tanh(gi[2] + reset * gh[2])
    return new + update * (h - new)


class StepGraph(nn.Module):
    """One frame of a GestureModel in eval mode as a pure function of explicit state tensors."""

    def __init__(self, model: GestureModel) -> None:
        super().__init__()
        self.model = model
        self.eval()

    def forward(
        self,
        audio: Tensor,
        style: Tensor,
        speech_hist_1: Tensor,
        speech_hist_2: Tensor,
        hidden: Tensor,
        prev_pose: Tensor,
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """(inputs as in the module docstring) -> (pose, speech_hist_1_out, speech_hist_2_out, hidden_out)."""
        encoder, generator = self.model.speech_encoder, self.model.generator
        h1, hist_1 = _conv_window(encoder.conv_1, speech_hist_1, audio)
        h2, hist_2 = _conv_window(encoder.conv_2, speech_hist_2, F.elu(h1))
        x = torch.cat([encoder.out(F.elu(h2)), prev_pose], dim=-1)
        new_hidden = []
        for layer, (cell, film) in enumerate(zip(generator.cells, generator.film)):
            gamma, beta = film(style).chunk(2, dim=-1)  # the full condition: no shape test for the tracer to warn on
            h = _gru_cell(cell, x, hidden[layer])
            new_hidden.append(h)
            x = (1.0 + gamma) * h + beta
        return generator.out(x), hist_1, hist_2, torch.stack(new_hidden)


def state_shapes(model: GestureModel, batch: int) -> dict[str, tuple[int, ...]]:
    """Shape of every graph input for `batch` streams."""
    encoder, generator = model.speech_encoder, model.generator
    return {
        "audio": (batch, encoder.in_dim),
        "style": (batch, generator.cond_dim),
        "speech_hist_1": (batch, encoder.conv_1.conv.in_channels, encoder.conv_1.kernel_size - 1),
        "speech_hist_2": (batch, encoder.conv_2.conv.in_channels, encoder.conv_2.kernel_size - 1),
        "hidden": (len(generator.cells), batch, generator.gru_size),
        "prev_pose": (batch, generator.pose_dim),
    }


def metadata(model: PretrainedModel) -> dict[str, str]:
    """What a consumer needs besides the graph, as ONNX metadata_props (JSON strings)."""
    return {
        "gesturecast.io": json.dumps(
            {"inputs": list(INPUT_NAMES), "outputs": list(OUTPUT_NAMES), "state": [list(p) for p in STATE_PAIRS]}
        ),
        "gesturecast.fps": json.dumps(model.fps),
        "gesturecast.config": json.dumps(model.config.to_dict()),
        "gesturecast.layout": json.dumps(model.layout.to_dict()),
        "gesturecast.skeleton": json.dumps(model.skeleton.to_dict()),
        "gesturecast.audio_norm": json.dumps(model.audio_norm.to_dict()),
        "gesturecast.motion_norm": json.dumps(model.motion_norm.to_dict()),
        "gesturecast.styles": json.dumps({name: mu.tolist() for name, (mu, _) in model.styles.items()}),
        "gesturecast.rest_pose": json.dumps(model.initial_pose().tolist()),
    }


def export_step_bytes(model: PretrainedModel) -> bytes:
    """The step graph of `model` as a serialised ONNX model (dynamic batch axis, metadata attached)."""
    try:
        import onnx
    except ImportError:
        raise GesturecastError("ONNX export needs the onnx package: pip install 'gesturecast[onnx]'") from None
    was_training = model.model.training
    graph = StepGraph(model.model)  # in eval mode, which the exporter restores afterwards (it re-applies the
    # wrapper's mode to every sub-module: a wrapper left in training mode would switch dropout on in `model`)
    example = tuple(torch.zeros(shape) for shape in state_shapes(model.model, 1).values())
    batch_axis = {name: {1 if name.startswith("hidden") else 0: "batch"} for name in INPUT_NAMES + OUTPUT_NAMES}
    buffer = io.BytesIO()
    with warnings.catch_warnings(), torch.no_grad():
        # The TorchScript exporter is deprecated in favour of dynamo, which needs onnxscript; this graph is
        # plain tensor math, which the TorchScript exporter handles exactly.
        warnings.simplefilter("ignore", (DeprecationWarning, FutureWarning, UserWarning))
        torch.onnx.export(
            graph,
            example,
            buffer,
            input_names=list(INPUT_NAMES),
            output_names=list(OUTPUT_NAMES),
            dynamic_axes=batch_axis,
            opset_version=OPSET,
            dynamo=False,
        )
    model.model.train(was_training)
    proto = onnx.load_from_string(buffer.getvalue())
    inputs = {i.name: i for i in proto.graph.input}
    for output in proto.graph.output:  # the exporter loses some static sizes: each output has its state's shape
        state = next(s for s, o in STATE_PAIRS if o == output.name)
        output.type.CopyFrom(inputs[state].type)
    for key, value in metadata(model).items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    proto.producer_name = "gesturecast"
    onnx.checker.check_model(proto)
    return proto.SerializeToString()


def export_step(model: PretrainedModel, out: str | Path) -> Path:
    """Write the step graph of `model` to `out` (atomically); returns the path."""
    path = Path(out)
    data = export_step_bytes(model)
    with atomic_write(path, "wb") as stream:
        stream.write(data)
    return path
