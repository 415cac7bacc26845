"""Streaming base of the torch networks: a module steps one frame at a time on an explicit, typed state owned by
the caller (the states and why they are explicit: model/nets/states.py)."""

from __future__ import annotations

import abc
from typing import Generic, TypeVar

import torch
from torch import Tensor, nn

from gesturecast.model.nets.states import StreamState

S = TypeVar("S", bound=StreamState)


def new_zeros(module: nn.Module, *shape: int) -> Tensor:
    """Zeros on the device and in the dtype of `module`'s parameters (for preallocated state buffers)."""
    reference = next(module.parameters())
    return torch.zeros(*shape, dtype=reference.dtype, device=reference.device)


class StreamingModule(nn.Module, Generic[S], abc.ABC):
    """A module with a sequence `forward` and a frame `step` computing the same function causally.

    Subclasses also define `init_state(batch, ...) -> S` (the state of a stream that has seen nothing);
    its arguments beyond `batch` differ per module (the generator needs the style, for instance).
    """

    @abc.abstractmethod
    def step(self, x: Tensor, state: S) -> tuple[Tensor, S]:
        """Consume one frame `x` (B, ...) and return the output frame and the (updated) state."""
