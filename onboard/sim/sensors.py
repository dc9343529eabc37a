"""What the boat's sensors make of the simulated lake, in the form the local stack consumes.

- The camera, after segmentation and waterline tracking, gives one range per image column:
  where the water ends along that column's bearing (seed paper Section V-B1). Here the
  columns' rays are cast against the obstacles a camera can see (rocks, logs, weeds, shore),
  with a little range noise; a ray that meets nothing ends at the maximum range (open water).
- The Ping360 sweeps a sector beam by beam; each beam is simulated as intensities
  (`onboard.sim.sonar.ping360_scan`) against the obstacles a sonar sees (rocks, shallow rocks,
  shore), so the real detector runs on it.
- The echosounder gives the depth under the boat, shallowing towards shallow rocks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from onboard.sim.world import Obstacle

__all__ = [
    "CAMERA_KINDS",
    "SONAR_KINDS",
    "CameraModel",
    "depth_under",
    "first_circle",
]

Array = npt.NDArray[np.float64]

CAMERA_KINDS = frozenset({"rock", "log", "weeds", "shore", "blockage"})
SONAR_KINDS = frozenset({"rock", "shallow", "shore", "blockage"})


def first_circle(
    x: float, y: float, bearings: Array, obstacles: Sequence[Obstacle]
) -> tuple[Array, npt.NDArray[np.intp], Array]:
    """Range to, and index of, the first circle along each bearing (inf, -1 when none), and
    how central the ray meets it (1 through the centre, 0 grazing its edge)."""
    n = len(bearings)
    if not obstacles:
        return np.full(n, np.inf), np.full(n, -1, dtype=np.intp), np.zeros(n)
    centres = np.array([(o.x - x, o.y - y) for o in obstacles])
    radii = np.array([o.radius_m for o in obstacles])
    d = np.column_stack([np.cos(bearings), np.sin(bearings)])  # (n, 2)
    b = d @ centres.T  # (n, m): projection of each centre on each ray
    c = (centres**2).sum(axis=1) - radii**2  # (m,): negative when inside the circle
    disc = b * b - c
    near = np.where(c < 0, 0.0, b - np.sqrt(np.clip(disc, 0.0, None)))
    near = np.where((disc >= 0) & (near >= 0), near, np.inf)
    index = np.argmin(near, axis=1)
    rows = np.arange(n)
    found = near[rows, index]
    central = np.sqrt(np.clip(disc[rows, index], 0.0, None)) / radii[index]
    return found, np.where(np.isfinite(found), index, -1).astype(np.intp), central


def _ray_hits(
    x: float, y: float, bearings: Array, obstacles: Sequence[Obstacle], max_range_m: float
) -> Array:
    """Range to the first circle along each bearing (max_range_m when none)."""
    out: Array = np.minimum(first_circle(x, y, bearings, obstacles)[0], max_range_m)
    return out


@dataclass(frozen=True)
class CameraModel:
    fov_rad: float = math.radians(80.0)
    columns: int = 48
    max_range_m: float = 20.0
    range_sigma_m: float = 0.15

    def scan(
        self,
        x: float,
        y: float,
        heading: float,
        obstacles: Sequence[Obstacle],
        rng: np.random.Generator,
    ) -> tuple[Array, Array]:
        """(hits, misses): the waterline's 3-D points in the plane, and the free ends of the
        columns that saw open water."""
        seen = [o for o in obstacles if o.kind in CAMERA_KINDS]
        bearings = heading + np.linspace(-self.fov_rad / 2, self.fov_rad / 2, self.columns)
        ranges = _ray_hits(x, y, bearings, seen, self.max_range_m)
        hit = ranges < self.max_range_m
        ranges = np.where(
            hit, ranges + rng.normal(0.0, self.range_sigma_m, len(ranges)), ranges
        ).clip(0.0)
        pts = np.column_stack([x + ranges * np.cos(bearings), y + ranges * np.sin(bearings)])
        return pts[hit], pts[~hit]


def depth_under(x: float, y: float, obstacles: Sequence[Obstacle], deep_m: float = 5.0) -> float:
    """The echosounder: deep water, shoaling towards shallow rocks (to 0.5 m at their edge)."""
    depth = deep_m
    for o in obstacles:
        if o.kind == "shallow":
            edge = max(0.0, math.dist((x, y), (o.x, o.y)) - o.radius_m)
            depth = min(depth, 0.5 + 0.35 * edge)
    return depth
