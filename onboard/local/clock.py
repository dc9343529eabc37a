"""The Jetson's stamps on the Atom's clock, and the pose the boat had at a stamp.

Each computer stamps with its own monotonic clock, and the two share no epoch. A perception
message's delay (arrival on the Atom minus its stamp, both in seconds) is the clocks' offset
plus the time it was in flight; the least delay over a window is the offset plus the least
flight time, a few milliseconds on the boat's Ethernet. So a stamp maps onto the Atom's clock
as the stamp plus that least delay. A camera frame 0.3 s old then lands where the boat was
0.3 s ago, not where it is now: at 1 m/s and a turn of 0.5 rad/s, 0.3 m and 9 degrees.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from collections import deque
from dataclasses import dataclass, field

__all__ = ["ClockOffset", "PoseHistory"]


@dataclass
class ClockOffset:
    """The least (arrival - stamp) over the last `window` messages."""

    window: int = 200
    _delays: deque[float] = field(default_factory=deque)

    def observe(self, stamp_s: float, arrived_s: float) -> None:
        self._delays.append(arrived_s - stamp_s)
        while len(self._delays) > self.window:
            self._delays.popleft()

    @property
    def offset_s(self) -> float | None:
        return min(self._delays) if self._delays else None

    def to_local(self, stamp_s: float, default_s: float) -> float:
        """The stamp on this computer's clock; `default_s` before any message was seen."""
        offset = self.offset_s
        return default_s if offset is None else stamp_s + offset


@dataclass
class PoseHistory:
    """The boat's recent poses (x, y, heading), looked up at any time by interpolation."""

    seconds: float = 5.0
    _t: list[float] = field(default_factory=list)
    _poses: list[tuple[float, float, float]] = field(default_factory=list)

    def add(self, t: float, x: float, y: float, heading: float) -> None:
        if self._t and t <= self._t[-1]:
            self._t[-1], self._poses[-1] = t, (x, y, heading)
            return
        self._t.append(t)
        self._poses.append((x, y, heading))
        cut = bisect_left(self._t, t - self.seconds)
        if cut > 0:
            del self._t[:cut], self._poses[:cut]

    def at(self, t: float) -> tuple[float, float, float] | None:
        """The pose at `t`, interpolated (the heading the short way round); the oldest or the
        newest outside what is kept; None when empty."""
        if not self._t:
            return None
        i = bisect_left(self._t, t)
        if i == 0:
            return self._poses[0]
        if i == len(self._t):
            return self._poses[-1]
        t0, t1 = self._t[i - 1], self._t[i]
        (x0, y0, h0), (x1, y1, h1) = self._poses[i - 1], self._poses[i]
        w = (t - t0) / (t1 - t0)
        turn = math.remainder(h1 - h0, math.tau)
        return x0 + w * (x1 - x0), y0 + w * (y1 - y0), h0 + w * turn
