"""Stopping a command on Ctrl-C or SIGTERM: the one place the commands install signal handlers."""

from __future__ import annotations

import signal
import threading

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def stop_on_signals() -> threading.Event:
    """An event that SIGINT and SIGTERM set, so a frame loop ends cleanly (recordings complete, sockets closed).
    The handlers are Python-level and stay after the command (a second Ctrl-C while the summary prints changes
    nothing): never SIG_IGN, which would outlive the call in-process and be inherited by every process started
    afterwards (a multiprocessing Pool could then never terminate its workers)."""
    stop = threading.Event()
    for signum in STOP_SIGNALS:
        signal.signal(signum, lambda *_: stop.set())
    return stop


def ignore_signals() -> None:
    """Ignore SIGINT and SIGTERM from now on: only for the console script's own exit, once its work is done."""
    for signum in STOP_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)
