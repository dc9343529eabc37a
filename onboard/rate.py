"""A loop at a fixed rate on the monotonic clock that says how late it runs."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

__all__ = ["RateLoop"]


@dataclass
class RateLoop:
    rate_hz: float
    clock: Callable[[], float] = time.monotonic
    sleep: Callable[[float], None] = time.sleep
    ticks: int = 0
    overruns: int = 0
    max_lag_s: float = 0.0
    _next: float | None = field(default=None, repr=False)

    def wait(self) -> float:
        """Sleep until the next tick; the lag (seconds late) of this tick."""
        period = 1.0 / self.rate_hz
        now = self.clock()
        if self._next is None:
            self._next = now
        lag = now - self._next
        if lag > period:  # a whole period late: skip ahead rather than burst
            self.overruns += 1
            self._next = now
        elif lag < 0:
            self.sleep(-lag)
            lag = 0.0
        self.max_lag_s = max(self.max_lag_s, lag)
        self._next += period
        self.ticks += 1
        return lag
