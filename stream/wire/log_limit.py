"""A log that a flood cannot fill: at most `lines` messages per `interval` seconds are logged, the rest counted and
reported as one "suppressed" line when the next interval starts (or on `flush`). Used for the messages a remote
client can cause at will (refused WebSocket handshakes)."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable


class RateLimitedLog:
    """Warnings to `logger`, at most `lines` per `interval` s; not thread-safe (one event loop calls it)."""

    def __init__(
        self,
        logger: logging.Logger,
        lines: int = 10,
        interval: float = 10.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.logger, self.lines, self.interval, self._clock = logger, int(lines), float(interval), clock
        self._started = float("-inf")
        self._logged = 0
        self.suppressed = 0

    def warning(self, message: str, *args: object) -> None:
        """Log `message % args` unless this interval's quota is used up (then only count it)."""
        now = self._clock()
        if now - self._started >= self.interval:
            self.flush()
            self._started, self._logged = now, 0
        if self._logged < self.lines:
            self._logged += 1
            self.logger.warning(message, *args)
        else:
            self.suppressed += 1

    def flush(self) -> None:
        """Log how many messages were suppressed since the last such line, if any."""
        if self.suppressed:
            self.logger.warning(
                "suppressed %d similar messages (at most %d are logged per %g s)",
                self.suppressed,
                self.lines,
                self.interval,
            )
            self.suppressed = 0
