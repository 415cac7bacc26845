"""The torch side of a loaded model: its networks built from a checkpoint's arrays, and the step backend that runs a
torch GestureModel (fp32 packed, or int8) behind the numpy boundary every step backend shares."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.core.threads import threads_for_torch
from gesturecast.model.inference.packed import PackedStep
from gesturecast.model.nets.checkpoint import as_tensors
from gesturecast.model.nets.config import ModelConfig
from gesturecast.model.nets.networks import GestureModel
from gesturecast.model.nets.states import GestureState


def weights_mismatch(expected: Mapping[str, torch.Tensor], weights: object) -> str | None:
    """What keeps `weights` (tensors or numpy arrays) from loading into a model whose state dict is `expected` (None
    when they fit)."""
    if not isinstance(weights, dict):
        return "the weights are not a mapping of tensors"

    def shape(value: object) -> tuple[int, ...] | None:
        return tuple(value.shape) if isinstance(value, (torch.Tensor, np.ndarray)) else None

    wrong = [key for key in expected if key in weights and shape(weights[key]) != tuple(expected[key].shape)]
    missing = [key for key in expected if key not in weights]
    unexpected = [key for key in weights if key not in expected]
    if wrong:
        key = wrong[0]
        found = list(shape(weights[key])) if shape(weights[key]) is not None else type(weights[key]).__name__
        first = f"{key} is {found} in the file, {list(expected[key].shape)} for the config"
    elif missing:
        first = f"{missing[0]} is missing"
    elif unexpected:
        first = f"{unexpected[0]} is not part of the model"
    else:
        return None
    count = len(wrong) + len(missing) + len(unexpected)
    return f"{count} tensor{'s' if count > 1 else ''} do not fit, e.g. {first}"


def build_model(config: ModelConfig, pose_dim: int, weights: object) -> GestureModel:
    """The networks of `config` holding `weights`, in eval mode; the shapes are checked on a storage-less (meta) copy
    first, so another config's weights give a clear error and a crafted config cannot allocate huge tensors."""
    threads_for_torch()
    with torch.device("meta"):
        expected = GestureModel(config, pose_dim).state_dict()
    problem = weights_mismatch(expected, weights)
    if problem is not None:
        raise GesturecastError(f"weights do not fit its config '{config.name}' (saved by another config?): {problem}")
    model = GestureModel(config, pose_dim)
    model.load_state_dict(as_tensors(weights))
    return model.eval()


def _tensor(x: np.ndarray) -> torch.Tensor:
    """A float32 tensor of an array (sharing its memory when it is float32 already)."""
    return torch.as_tensor(np.asarray(x, dtype=np.float32))


class TorchStepBackend:
    """A torch GestureModel stepped on numpy arrays: conditions, rest pose and audio frames in, poses out (the
    state's leaves stay tensors), without autograd history; an fp32 model's frame steps run `PackedStep`."""

    def __init__(self, model: GestureModel) -> None:
        self.model = model
        self._packed = PackedStep(model) if PackedStep.packable(model) else None
        threads_for_torch()

    @property
    def lean_step(self) -> PackedStep | None:
        """The PackedStep that `step` runs for an fp32 model; None for an int8 one (the modules' own step)."""
        return self._packed

    def init_state(self, batch: int, style_embedding: np.ndarray, y0: np.ndarray) -> GestureState:
        """GestureModel.init_state of `batch` streams with this style (or condition) and y_{-1} = y0."""
        with torch.no_grad():
            return self.model.init_state(batch, _tensor(style_embedding), _tensor(y0))

    def restyle(self, state: GestureState, style_embedding: np.ndarray) -> GestureState:
        """GestureModel.restyle: another style or condition (B, ·) or (·,), the motion state kept."""
        with torch.no_grad():
            if self._packed is None:
                return self.model.restyle(state, _tensor(style_embedding))
            self._packed.restyle(state.generator, _tensor(style_embedding))
            return state

    def step(self, audio_frame: np.ndarray, state: GestureState) -> tuple[np.ndarray, GestureState]:
        """One audio feature frame (B, in_dim) -> pose features y_t (B, D), as GestureModel.step."""
        with torch.no_grad():
            if self._packed is None:
                y, state = self.model.step(_tensor(audio_frame), state)
            else:
                y = self._packed(_tensor(audio_frame), state)
        return y.numpy(), state
