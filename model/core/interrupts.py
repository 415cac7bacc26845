"""Signals during long batch work (training, preparation): SIGTERM raised as KeyboardInterrupt like Ctrl-C, so the
same cleanup runs (temporary files removed, worker processes ended), and both deferred while a file is being
finished, so a stop never leaves half of a checkpoint. Handlers are installed only in the main thread and always
restored; elsewhere both helpers change nothing."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


@contextmanager
def _handlers(handler: Callable[[int, FrameType | None], object]) -> Iterator[None]:
    """Install `handler` for SIGINT and SIGTERM for the block (main thread only), then restore the previous ones."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.signal(signum, handler) for signum in STOP_SIGNALS}
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


@contextmanager
def interrupt_on_signals() -> Iterator[None]:
    """Within the block SIGINT and SIGTERM both raise KeyboardInterrupt in the main thread."""
    with _handlers(_interrupt):
        yield


@contextmanager
def signals_deferred() -> Iterator[None]:
    """Within the block SIGINT and SIGTERM are held; one that arrived raises KeyboardInterrupt when it ends."""
    arrived: list[int] = []
    with _handlers(lambda signum, _frame: arrived.append(signum)):
        yield
    if arrived:
        raise KeyboardInterrupt(signal.Signals(arrived[0]).name)
