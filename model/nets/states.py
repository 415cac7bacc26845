"""The streaming states of the gesture model: small typed dataclasses a caller owns and a frame step updates.

In the style of kyutai moshi's modules/streaming.py, each streaming module has a small state, `init_state(batch,
...)` and `step(x_t, state) -> (y_t, state)`. Unlike moshi's `with module.streaming():`, which keeps the state
inside the module, the state here is passed explicitly, because:
- the module then holds only weights, so one model serves any number of streams (avatars, tests, threads) at once,
  and the sequence `forward` can never be perturbed by a stream left open;
- many avatars batch into one state of batch B (rows never mix), one step call per frame for all;
- a state is a plain value: it can be cloned to branch a stream, or inspected.
For the real-time loop `step` writes the new frame into the state's preallocated buffers in place and returns the
same state object (nothing grows per frame); `clone()` a state to keep the old one.

The leaves are torch tensors (the torch networks' steps) or numpy arrays (the numpy step, which never imports
torch: model/inference/numpy_step.py); this module works on both and imports neither library's networks.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from gesturecast.model.core.arrays import is_torch

T = TypeVar("T", bound="StreamState")


def is_leaf(value: Any) -> bool:
    """Whether `value` is an array leaf of a state (a numpy array or a torch tensor)."""
    return isinstance(value, np.ndarray) or is_torch(value)


def _map_leaves(value: Any, fn: Any) -> Any:
    """Apply `fn` to every array inside nested states, tuples and lists; other values pass through."""
    if is_leaf(value):
        return fn(value)
    if isinstance(value, StreamState):
        return value._map(fn)
    if isinstance(value, (tuple, list)):
        return type(value)(_map_leaves(item, fn) for item in value)
    return value


@dataclass
class StreamState:
    """Base of every streaming state: a dataclass whose fields are arrays, nested states or plain values."""

    def _map(self: T, fn: Any) -> T:
        """A new state of the same type with `fn` applied to every array leaf."""
        return type(self)(**{f.name: _map_leaves(getattr(self, f.name), fn) for f in dataclasses.fields(self)})

    def clone(self: T) -> T:
        """An independent copy: stepping the copy never changes this state."""
        return self._map(lambda leaf: leaf.copy() if isinstance(leaf, np.ndarray) else leaf.clone())


@dataclass
class ConvState(StreamState):
    """Mirrored ring buffer (B, C_in, 2k) of the last k inputs: slot p and p+k hold the same frame, so the window
    buffer[..., pos+1 : pos+1+k] is always the last k inputs oldest-first, without shifting."""

    buffer: Any
    pos: int


@dataclass
class SpeechState(StreamState):
    """Ring buffers of the speech encoder's two causal convolutions."""

    conv_1: ConvState
    conv_2: ConvState


@dataclass
class GeneratorState(StreamState):
    """GRU hiddens (layers, B, H), the previous prediction y_{t-1} (B, D) and the cached FiLM (layers, B, H)."""

    hidden: Any
    prev: Any
    gamma: Any
    beta: Any


@dataclass
class GestureState(StreamState):
    """Everything one batch of live streams carries between frames."""

    speech: SpeechState
    generator: GeneratorState
