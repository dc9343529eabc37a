"""A local tangent plane: metres east and north of an origin, for a lake-sized area.

An equirectangular projection about the origin: over a few kilometres its error is
centimetres, far below GPS noise, and it is cheap enough for every control step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["EARTH_RADIUS_M", "LocalFrame"]

EARTH_RADIUS_M = 6_371_008.8


@dataclass(frozen=True)
class LocalFrame:
    lon0: float
    lat0: float

    @property
    def _k(self) -> tuple[float, float]:
        k = math.pi / 180 * EARTH_RADIUS_M
        return k * math.cos(math.radians(self.lat0)), k

    def to_xy(self, lon: float, lat: float) -> tuple[float, float]:
        kx, ky = self._k
        return (lon - self.lon0) * kx, (lat - self.lat0) * ky

    def to_lonlat(self, x: float, y: float) -> tuple[float, float]:
        kx, ky = self._k
        return self.lon0 + x / kx, self.lat0 + y / ky
