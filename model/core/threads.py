"""How many threads this process computes on: torch's intra-op pool and numpy's BLAS, set together.

torch's `set_num_threads` does not reach numpy's OpenBLAS, which otherwise uses every core; the numpy
step backend (model/inference/numpy_step.py) multiplies on it, so a stream that asks for one thread must limit both.
"""

from __future__ import annotations

import torch
from threadpoolctl import threadpool_limits


def set_threads(threads: int) -> None:
    """Use `threads` intra-op threads in torch and in every BLAS library loaded so far (process-wide)."""
    torch.set_num_threads(threads)
    threadpool_limits(limits=threads, user_api="blas")
