"""Streaming base: a module steps one frame at a time on an explicit, typed state owned by the caller.

In the style of kyutai moshi's modules/streaming.py, each streaming module has a small state (a
dataclass of tensors), `init_state(batch, ...)` and `step(x_t, state) -> (y_t, state)`. Unlike
moshi's `with module.streaming():`, which keeps the state inside the module, the state here is
passed explicitly, because:
- the module then holds only weights, so one model serves any number of streams (avatars, tests,
  threads) at once, and the sequence `forward` can never be perturbed by a stream left open;
- many avatars batch into one state of batch B (rows never mix), one step call per frame for all;
- a state is a plain value: it can be cloned to branch a stream, moved to a device, or inspected.
For the real-time loop `step` writes the new frame into the state's preallocated buffers in place
and returns the same state object (nothing grows per frame); `clone()` a state to keep the old one.
"""

from __future__ import annotations

import abc
import dataclasses
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import torch
from torch import Tensor, nn

T = TypeVar("T", bound="StreamState")
S = TypeVar("S", bound="StreamState")


def _map_leaves(value: Any, fn: Any) -> Any:
    """Apply `fn` to every tensor inside nested states, tuples and lists; other values pass through."""
    if isinstance(value, Tensor):
        return fn(value)
    if isinstance(value, StreamState):
        return value._map(fn)
    if isinstance(value, (tuple, list)):
        return type(value)(_map_leaves(item, fn) for item in value)
    return value


@dataclass
class StreamState:
    """Base of every streaming state: a dataclass whose fields are tensors, nested states or plain values."""

    def _map(self: T, fn: Any) -> T:
        """A new state of the same type with `fn` applied to every tensor leaf."""
        return type(self)(**{f.name: _map_leaves(getattr(self, f.name), fn) for f in dataclasses.fields(self)})

    def clone(self: T) -> T:
        """An independent copy: stepping the copy never changes this state."""
        return self._map(lambda tensor: tensor.clone())

    def to(self: T, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> T:
        """The state moved to `device`, with floating tensors cast to `dtype` (like `nn.Module.to`)."""

        def move(tensor: Tensor) -> Tensor:
            cast = dtype if dtype is not None and tensor.is_floating_point() else None
            return tensor.to(device=device, dtype=cast)

        return self._map(move)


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
