"""The onnxruntime step backend of the streaming generator (`--backend onnx`).

It runs the graph of `gesturecast.model.inference.onnx_export` (one frame, explicit state tensors) and offers the
same three calls as `GestureModel` — init_state, restyle, step — so StreamingGenerator and the
benchmark step it like the torch model, for one stream or a batch of B streams.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.inference.numpy_step import batch_rows
from gesturecast.model.inference.onnx_export import INPUT_NAMES, OUTPUT_NAMES, STATE_PAIRS, export_step_bytes
from gesturecast.model.inference.pretrained import PretrainedModel


@dataclass
class OnnxState:
    """The graph's inputs other than the audio frame (style and state tensors), float32, batch first."""

    feeds: dict[str, np.ndarray]

    @property
    def batch(self) -> int:
        """Number of streams."""
        return int(self.feeds["prev_pose"].shape[0])


class OnnxStepBackend:
    """An onnxruntime session of the step graph on `threads` intra-op threads (one is best: docs/design.md,
    "Performance")."""

    def __init__(self, model: bytes | str | Path, threads: int = 1) -> None:
        try:
            import onnxruntime
        except ImportError:
            raise GesturecastError("--backend onnx needs onnxruntime: pip install 'gesturecast[onnx]'") from None
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        options.execution_mode = onnxruntime.ExecutionMode.ORT_SEQUENTIAL
        options.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_ENABLE_ALL
        source = model if isinstance(model, bytes) else str(model)
        try:
            self.session = onnxruntime.InferenceSession(source, options, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types for unreadable models
            where = "<in-memory model>" if isinstance(model, bytes) else model
            raise InputFileError(where, f"not a usable ONNX step graph: {str(exc).splitlines()[0]}") from None
        inputs = {i.name: i.shape for i in self.session.get_inputs()}
        if tuple(inputs) != INPUT_NAMES or tuple(o.name for o in self.session.get_outputs()) != OUTPUT_NAMES:
            raise GesturecastError(f"ONNX graph has inputs {tuple(inputs)}: not a gesturecast step graph")
        self._shapes = {name: [d if isinstance(d, int) else None for d in shape] for name, shape in inputs.items()}

    @classmethod
    def from_model(cls, model: PretrainedModel, threads: int = 1) -> OnnxStepBackend:
        """Export `model`'s step graph in memory and open it."""
        return cls(export_step_bytes(model), threads)

    def _zeros(self, name: str, batch: int) -> np.ndarray:
        """An all-zero input tensor for `batch` streams (the batch axis is the only dynamic one)."""
        return np.zeros([batch if d is None else d for d in self._shapes[name]], dtype=np.float32)

    def _condition(self, style: np.ndarray) -> np.ndarray:
        """The graph's style input: a style embedding shorter than it gets the choice latent's prior mean (zeros)
        appended, as GestureGenerator.condition does; a full condition is returned as it is."""
        style = np.asarray(style, dtype=np.float32)
        missing = self._shapes["style"][1] - style.shape[-1]
        if missing <= 0:
            return style
        return np.concatenate([style, np.zeros((*style.shape[:-1], missing), np.float32)], axis=-1)

    def init_state(self, batch: int, style_embedding: np.ndarray, y0: np.ndarray) -> OnnxState:
        """State of `batch` streams that heard nothing, with this style and y_{-1} = y0."""
        feeds = {name: self._zeros(name, batch) for name in INPUT_NAMES[2:]}
        feeds["style"] = batch_rows(
            self._condition(style_embedding), batch, self._shapes["style"][1], "style embedding"
        )
        feeds["prev_pose"] = batch_rows(y0, batch, self._shapes["prev_pose"][1], "initial pose features")
        return OnnxState(feeds)

    def restyle(self, state: OnnxState, style_embedding: np.ndarray) -> OnnxState:
        """Switch to another style embedding without resetting the motion."""
        state.feeds["style"] = batch_rows(
            self._condition(style_embedding), state.batch, self._shapes["style"][1], "style embedding"
        )
        return state

    def step(self, audio_frame: np.ndarray, state: OnnxState) -> tuple[np.ndarray, OnnxState]:
        """One normalised audio feature frame (B, 81) -> y_t (B, D), advancing `state`."""
        feeds = dict(state.feeds, audio=np.ascontiguousarray(audio_frame, dtype=np.float32))
        outputs = dict(zip(OUTPUT_NAMES, self.session.run(OUTPUT_NAMES, feeds)))
        for state_name, output_name in STATE_PAIRS:
            state.feeds[state_name] = outputs[output_name]
        return outputs["pose"], state
