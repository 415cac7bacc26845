"""How many threads this process computes on: numpy's BLAS and torch's intra-op pool, set together.

torch's `set_num_threads` does not reach numpy's OpenBLAS, which otherwise uses every core; the numpy
step backend (model/inference/numpy_step.py) multiplies on it, so a stream that asks for one thread must limit both.
torch is only set when it is in use already: the live numpy path never imports it, and `threads_for_torch` applies
the count asked for here when torch comes in later.
"""

from __future__ import annotations

import sys

from threadpoolctl import threadpool_limits

_asked: int | None = None


def set_threads(threads: int) -> None:
    """Use `threads` threads in every BLAS library loaded so far and in torch's intra-op pool (process-wide)."""
    global _asked
    _asked = threads
    threadpool_limits(limits=threads, user_api="blas")
    threads_for_torch()


def threads_for_torch() -> None:
    """Give torch the thread count `set_threads` was last asked for, when torch is imported (call after importing)."""
    torch = sys.modules.get("torch")
    if torch is not None and _asked is not None:
        torch.set_num_threads(_asked)
