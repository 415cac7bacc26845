"""Read the zip archives `torch.save` writes as plain data with numpy arrays for its tensors, without importing torch.

A live stream on the numpy step never needs torch, and importing it is most of a launch (docs/performance.md), so a
checkpoint is read here: the archive's `data.pkl` is unpickled with only the three globals a checkpoint of tensors
and plain data uses (a tensor's rebuild function, its storage types, OrderedDict); any other global is refused with
`pickle.UnpicklingError`, as `torch.load(weights_only=True)` refuses it, so a checkpoint that carries code is never
run. Each storage is the archive member `data/<key>`, read once and shared by the tensors that view it.
"""

from __future__ import annotations

import collections
import io
import pickle
import zipfile
from typing import Any

import numpy as np

#: torch's legacy storage types (how torch.save names a tensor's element type) and their numpy dtypes.
STORAGE_DTYPES = {
    "DoubleStorage": np.float64,
    "FloatStorage": np.float32,
    "HalfStorage": np.float16,
    "LongStorage": np.int64,
    "IntStorage": np.int32,
    "ShortStorage": np.int16,
    "CharStorage": np.int8,
    "ByteStorage": np.uint8,
    "BoolStorage": np.bool_,
}


class _Storage:
    """Marks a storage type in the pickle (what `persistent_load` receives as the storage's type)."""

    def __init__(self, name: str) -> None:
        self.dtype = np.dtype(STORAGE_DTYPES[name])


def _rebuild_tensor(storage: np.ndarray, offset: int, size: tuple[int, ...], stride: tuple[int, ...], *_: Any) -> Any:
    """A tensor's values as a new contiguous numpy array: `size` elements from `offset` of its storage by `stride`."""
    if any(s < 0 for s in stride) or offset < 0:
        raise pickle.UnpicklingError("a tensor with a negative offset or stride")
    extent = offset + sum((n - 1) * s for n, s in zip(size, stride)) + 1 if all(size) else offset
    if extent > storage.shape[0]:
        raise pickle.UnpicklingError("a tensor reaches beyond its storage")
    strides = tuple(s * storage.itemsize for s in stride)
    return np.lib.stride_tricks.as_strided(storage[offset:], shape=tuple(size), strides=strides).copy()


class _Unpickler(pickle.Unpickler):
    """data.pkl's unpickler: tensors become numpy arrays; only the globals of tensors and plain data are allowed."""

    def __init__(self, data: bytes, archive: zipfile.ZipFile, prefix: str) -> None:
        super().__init__(io.BytesIO(data))
        self._archive, self._prefix = archive, prefix
        self._storages: dict[str, np.ndarray] = {}

    def find_class(self, module: str, name: str) -> Any:
        """The three globals a checkpoint of tensors and plain data uses; anything else is refused."""
        if (module, name) == ("torch._utils", "_rebuild_tensor_v2"):
            return _rebuild_tensor
        if module == "torch" and name in STORAGE_DTYPES:
            return _Storage(name)
        if (module, name) == ("collections", "OrderedDict"):
            return collections.OrderedDict
        raise pickle.UnpicklingError(f"global {module}.{name} is not allowed in a checkpoint")

    def persistent_load(self, pid: Any) -> np.ndarray:
        """A storage ("storage", type, key, location, numel) as a 1-D array of the archive member data/<key>."""
        if not (isinstance(pid, tuple) and len(pid) == 5 and pid[0] == "storage" and isinstance(pid[1], _Storage)):
            raise pickle.UnpicklingError(f"unknown persistent id {pid!r}")
        kind, key, numel = pid[1], str(pid[2]), int(pid[4])
        if key not in self._storages:
            raw = self._archive.read(f"{self._prefix}/data/{key}")
            if len(raw) < numel * kind.dtype.itemsize:
                raise pickle.UnpicklingError(f"storage {key} is shorter than its {numel} elements")
            self._storages[key] = np.frombuffer(raw, dtype=kind.dtype, count=numel)
        return self._storages[key]


def read_torch_archive(archive: zipfile.ZipFile) -> Any:
    """The object a `torch.save` zip archive holds, its tensors as numpy arrays (UnpicklingError for any global but
    those of tensors and plain data; other exceptions for damaged bytes)."""
    pickles = [name for name in archive.namelist() if name.endswith("/data.pkl")]
    if len(pickles) != 1:
        raise ValueError("not a torch archive: no single data.pkl")
    prefix = pickles[0][: -len("/data.pkl")]
    if f"{prefix}/byteorder" in archive.namelist() and archive.read(f"{prefix}/byteorder") != b"little":
        raise ValueError("a big-endian torch archive")
    return _Unpickler(archive.read(pickles[0]), archive, prefix).load()
