"""The boat's footprint: a rectangle about its GPS antenna, heading along its length.

The local stack keeps the hull, not a point, clear of what it senses: the grid's obstacles
are inflated by the hull's half-diagonal plus a clearance, and the bow check sweeps the
hull's width. The simulator uses the same rectangle for contacts and for the clearance it
reports (hull to obstacle surface).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Protocol

__all__ = ["Hull"]


class _Circle(Protocol):
    @property
    def x(self) -> float: ...
    @property
    def y(self) -> float: ...
    @property
    def radius_m(self) -> float: ...


@dataclass(frozen=True)
class Hull:
    """A small survey ASV by default (a Clearpath Heron is 1.35 x 0.98 m)."""

    length_m: float = 1.3
    width_m: float = 0.9

    @property
    def radius_m(self) -> float:
        """The half-diagonal: the circle round the hull about its centre."""
        return math.hypot(self.length_m, self.width_m) / 2

    def clearance_m(self, x: float, y: float, heading: float, circle: _Circle) -> float:
        """Metres from the hull (centred at x, y) to the circle's edge; negative: they overlap."""
        dx, dy = circle.x - x, circle.y - y
        c, s = math.cos(heading), math.sin(heading)
        along, across = abs(dx * c + dy * s), abs(-dx * s + dy * c)
        out_a, out_c = along - self.length_m / 2, across - self.width_m / 2
        if out_a <= 0 and out_c <= 0:  # the centre is under the hull
            return max(out_a, out_c) - circle.radius_m
        return math.hypot(max(out_a, 0.0), max(out_c, 0.0)) - circle.radius_m

    def nearest_m(self, x: float, y: float, heading: float, circles: Iterable[_Circle]) -> float:
        """The least clearance to any of the circles (inf: none)."""
        return min((self.clearance_m(x, y, heading, o) for o in circles), default=math.inf)
