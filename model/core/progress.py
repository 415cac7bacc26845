"""A dependency-free progress line on stderr for long CLI jobs (prepare, train)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Redraws `label [####....] n/total extra` at most ten times a second; silent when not a TTY
    except for the final line, so logs and CI output stay short."""

    def __init__(self, total: int, label: str, stream: TextIO = sys.stderr) -> None:
        self.total = max(total, 1)
        self.label = label
        self.stream = stream
        self.count = 0
        self.started = time.perf_counter()
        self._last_draw = 0.0
        self._tty = stream.isatty()

    def update(self, count: int = 1, extra: str = "") -> None:
        """Advance by `count` and redraw if enough time has passed."""
        self.count += count
        now = time.perf_counter()
        if self._tty and (now - self._last_draw > 0.1 or self.count >= self.total):
            self._last_draw = now
            self.stream.write("\r" + self._line(extra))
            self.stream.flush()

    def close(self, extra: str = "") -> None:
        """Print the final state on its own line."""
        self.stream.write(("\r" if self._tty else "") + self._line(extra) + "\n")
        self.stream.flush()

    def _line(self, extra: str) -> str:
        done = min(self.count, self.total)
        filled = int(24 * done / self.total)
        elapsed = time.perf_counter() - self.started
        rate = done / elapsed if elapsed > 0 else 0.0
        return f"{self.label} [{'#' * filled}{'.' * (24 - filled)}] {done}/{self.total} {rate:.1f}/s {extra}".rstrip()
