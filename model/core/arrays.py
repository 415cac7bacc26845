"""Pick numpy or torch array functions by the inputs' type, so math is written once for both.

`namespace(*xs)` returns the torch namespace when any input is a tensor, else the numpy one; both
expose the same small set of functions with numpy-style names and an `axis` keyword. Torch is only
touched when the caller already imported it, so numpy-only users never pay for importing torch.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Union

import numpy as np

if TYPE_CHECKING:
    import torch

Array = Union[np.ndarray, "torch.Tensor"]


def is_torch(x: Any) -> bool:
    """True when `x` is a torch tensor (without importing torch if nobody has)."""
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(x, torch.Tensor)


def namespace(*xs: Any) -> Any:
    """The array namespace for these inputs: torch when any is a tensor, numpy otherwise."""
    if any(is_torch(x) for x in xs):
        return _torch_namespace()
    return NumpyNamespace


#: Each component's two successors (x: y, z), the index arrays of a cross product by rotated components.
_NEXT, _AFTER = np.array([1, 2, 0]), np.array([2, 0, 1])


class NumpyNamespace:
    """numpy functions under the shared names (float64 unless the inputs are already floating)."""

    name = "numpy"
    sqrt = staticmethod(np.sqrt)
    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    atan2 = staticmethod(np.arctan2)
    acos = staticmethod(np.arccos)
    abs = staticmethod(np.abs)
    where = staticmethod(np.where)
    zeros_like = staticmethod(np.zeros_like)
    ones_like = staticmethod(np.ones_like)
    moveaxis = staticmethod(np.moveaxis)

    @staticmethod
    def asarrays(*xs: Any) -> tuple[np.ndarray, ...]:
        """Each input as a floating ndarray; non-floating inputs take the first floating array's dtype."""
        if all(type(x) is np.ndarray and x.dtype.kind == "f" for x in xs):
            return xs  # the common case, kept cheap: per-frame decoding calls this thousands of times a second
        floating = (x.dtype for x in xs if isinstance(x, np.ndarray) and np.issubdtype(x.dtype, np.floating))
        dtype = next(floating, np.float64)
        out = []
        for x in xs:
            a = np.asarray(x)
            out.append(a if isinstance(x, np.ndarray) and np.issubdtype(a.dtype, np.floating) else a.astype(dtype))
        return tuple(out)

    @staticmethod
    def stack(xs: Sequence[Any], axis: int = -1) -> np.ndarray:
        """Stack after broadcasting the inputs to one shape."""
        shapes = {np.shape(x) for x in xs}
        return np.stack(xs if len(shapes) == 1 else np.broadcast_arrays(*xs), axis=axis)

    @staticmethod
    def concat(xs: Sequence[np.ndarray], axis: int = -1) -> np.ndarray:
        """Join along an existing axis."""
        return np.concatenate(xs, axis=axis)

    @staticmethod
    def clip(x: np.ndarray, lo: float | None = None, hi: float | None = None) -> np.ndarray:
        """Limit values to [lo, hi] (either bound may be None), by the ufuncs maximum and minimum (np.clip's own
        argument handling costs more than the arithmetic on the small arrays of one frame)."""
        out = x if lo is None else np.maximum(x, lo)
        return out if hi is None else np.minimum(out, hi)

    @staticmethod
    def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Cross product over the last axis (length 3), broadcasting the rest (by rotated components: np.cross's
        axis handling costs more than the arithmetic on the small arrays of one frame)."""
        return a[..., _NEXT] * b[..., _AFTER] - a[..., _AFTER] * b[..., _NEXT]

    @staticmethod
    def sum(x: np.ndarray, axis: int = -1, keepdims: bool = False) -> np.ndarray:
        """Sum along one axis (the ufunc's reduce: np.sum's own dispatch costs more than a frame's small sums)."""
        return np.add.reduce(x, axis=axis, keepdims=keepdims)

    @staticmethod
    def cumsum(x: np.ndarray, axis: int = 0) -> np.ndarray:
        """Running sum along one axis."""
        return np.cumsum(x, axis=axis)

    @staticmethod
    def argmax(x: np.ndarray, axis: int = -1) -> np.ndarray:
        """Index of the largest value along one axis."""
        return np.argmax(x, axis=axis)

    @staticmethod
    def zeros(shape: tuple[int, ...], like: Any = None) -> np.ndarray:
        """Zeros of `like`'s floating dtype (float64 when `like` is None or not floating)."""
        dtype = getattr(like, "dtype", None)
        if dtype is None or not np.issubdtype(dtype, np.floating):
            dtype = np.float64
        return np.zeros(shape, dtype=dtype)

    @staticmethod
    def eps(x: np.ndarray) -> float:
        """Machine epsilon of `x`'s dtype."""
        return float(np.finfo(x.dtype).eps)


@functools.cache
def _torch_namespace() -> type:
    """Build the torch namespace on first use (imports torch)."""
    import torch

    class TorchNamespace:
        """torch functions under the shared numpy-style names; all differentiable, none in place."""

        name = "torch"
        sqrt = staticmethod(torch.sqrt)
        sin = staticmethod(torch.sin)
        cos = staticmethod(torch.cos)
        atan2 = staticmethod(torch.atan2)
        acos = staticmethod(torch.acos)
        abs = staticmethod(torch.abs)
        where = staticmethod(torch.where)
        zeros_like = staticmethod(torch.zeros_like)
        ones_like = staticmethod(torch.ones_like)
        moveaxis = staticmethod(torch.moveaxis)

        @staticmethod
        def asarrays(*xs: Any) -> tuple[torch.Tensor, ...]:
            """Each input as a floating tensor on the first tensor's device (non-tensors take its dtype)."""
            ref = next(x for x in xs if isinstance(x, torch.Tensor))
            dtype = ref.dtype if ref.is_floating_point() else torch.get_default_dtype()
            out = []
            for x in xs:
                if isinstance(x, torch.Tensor):
                    out.append(x if x.is_floating_point() else x.to(dtype))
                else:
                    a = np.asarray(x)
                    a = a if a.flags.writeable else a.copy()  # torch wraps numpy memory, and warns on read-only
                    out.append(torch.as_tensor(a, dtype=dtype, device=ref.device))
            return tuple(out)

        @staticmethod
        def stack(xs: Sequence[Any], axis: int = -1) -> torch.Tensor:
            """Stack after broadcasting the inputs to one shape."""
            return torch.stack(torch.broadcast_tensors(*xs), dim=axis)

        @staticmethod
        def concat(xs: Sequence[torch.Tensor], axis: int = -1) -> torch.Tensor:
            """Join along an existing axis."""
            return torch.cat(list(xs), dim=axis)

        @staticmethod
        def clip(x: torch.Tensor, lo: float | None = None, hi: float | None = None) -> torch.Tensor:
            """Limit values to [lo, hi] (either bound may be None)."""
            return torch.clamp(x, min=lo, max=hi)

        @staticmethod
        def cross(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
            """Cross product over the last axis (length 3), broadcasting the rest."""
            return torch.linalg.cross(*torch.broadcast_tensors(a, b), dim=-1)

        @staticmethod
        def sum(x: torch.Tensor, axis: int = -1, keepdims: bool = False) -> torch.Tensor:
            """Sum along one axis."""
            return torch.sum(x, dim=axis, keepdim=keepdims)

        @staticmethod
        def cumsum(x: torch.Tensor, axis: int = 0) -> torch.Tensor:
            """Running sum along one axis."""
            return torch.cumsum(x, dim=axis)

        @staticmethod
        def argmax(x: torch.Tensor, axis: int = -1) -> torch.Tensor:
            """Index of the largest value along one axis."""
            return torch.argmax(x, dim=axis)

        @staticmethod
        def zeros(shape: tuple[int, ...], like: Any = None) -> torch.Tensor:
            """Zeros with `like`'s floating dtype and device (default dtype otherwise)."""
            floating = isinstance(like, torch.Tensor) and like.is_floating_point()
            dtype = like.dtype if floating else torch.get_default_dtype()
            device = like.device if isinstance(like, torch.Tensor) else None
            return torch.zeros(shape, dtype=dtype, device=device)

        @staticmethod
        def eps(x: torch.Tensor) -> float:
            """Machine epsilon of `x`'s dtype."""
            return float(torch.finfo(x.dtype).eps)

    return TorchNamespace
