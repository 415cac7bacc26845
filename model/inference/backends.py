"""Step backends: what steps the networks once per frame (numpy fp32 or int8, torch fp32 or int8, onnxruntime fp32), the
interface they share and the factory that picks one for a model. Light to import (the CLI reads its vocabulary)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

from gesturecast.model.core.errors import GesturecastError

if TYPE_CHECKING:
    import numpy as np

    from gesturecast.model.inference.pretrained import PretrainedModel

#: Step backends and precisions of `make_step_backend`.
BACKENDS = ("numpy", "torch", "onnx")
PRECISIONS = ("fp32", "int8")


class StepBackend(Protocol):
    """What a streaming generator steps once per frame, on float32 numpy arrays: the numpy step, its int8 twin
    (model/inference/int8_step.py), a torch GestureModel (model/inference/torch_step.py) or an onnxruntime
    session."""

    def init_state(self, batch: int, style_embedding: np.ndarray, y0: np.ndarray) -> Any: ...

    def restyle(self, state: Any, style_embedding: np.ndarray) -> Any: ...

    def step(self, audio_frame: np.ndarray, state: Any) -> tuple[np.ndarray, Any]: ...


def default_backend(precision: str = "fp32") -> str:
    """The step backend a precision runs on unless one is asked for: numpy for both (the fastest for one stream on
    these CPUs and as fast as torch in batches: numpy_step.py; int8 with onnxruntime's int8 products: int8_step.py)."""
    return "numpy"


def make_step_backend(
    model: PretrainedModel, backend: str | None = None, precision: str = "fp32", threads: int = 1
) -> StepBackend:
    """The step backend for `model`: numpy fp32 (the default), numpy int8 (the numpy step with onnxruntime's dynamic
    int8 products for the GRU cells and output), torch fp32 (its packed inference copy), torch int8 (torch's dynamic
    quantisation of the GestureModel) or onnxruntime fp32; `backend` None picks `default_backend(precision)`."""
    backend = default_backend(precision) if backend is None else backend
    if backend not in BACKENDS:
        raise GesturecastError(f"unknown backend {backend!r}: use one of {', '.join(BACKENDS)}")
    if precision not in PRECISIONS:
        raise GesturecastError(f"unknown precision {precision!r}: use one of {', '.join(PRECISIONS)}")
    if precision == "int8" and backend == "onnx":
        raise GesturecastError("the onnx backend runs fp32: int8 runs on the numpy (default) or torch backend")
    if backend == "onnx":
        from gesturecast.model.inference.onnx_runtime import OnnxStepBackend

        return OnnxStepBackend.from_model(model, threads)
    if backend == "numpy" and precision == "int8":
        from gesturecast.model.inference.int8_step import Int8StepModel

        return Int8StepModel(model.numpy_model, threads)
    if backend == "numpy":
        return model.numpy_model
    from gesturecast.model.inference.torch_step import TorchStepBackend

    if precision == "int8":
        from gesturecast.model.inference.int8 import quantize_model

        return TorchStepBackend(quantize_model(model.model))
    return TorchStepBackend(model.inference_model)
