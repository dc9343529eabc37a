"""A boat-centred occupancy grid fused from the camera and the sonar (seed paper Section V-C).

The grid (40 x 40 m of 0.5 m cells by default) stays centred on the boat and scrolls by whole
cells as it moves, so obstacles keep their place in the world. Its frame is the boat's
odometry: when the pose filter pulls the estimate towards a GPS fix, `shift` moves everything
mapped by the same amount (it was placed from the estimate before the pull), so obstacles
keep their place relative to the boat instead of jumping by the GPS's noise. Each sensor has its own
log-odds layer; the layers are summed. A layer's free evidence is clamped lower than its
occupied evidence, so that a camera seeing clear water over a shallow rock cannot outvote the
sonar's confirmed echo of it. A ray lowers the log-odds of the cells it crosses and
raises those of its hit cell and the hit's neighbours; rays are cut at the maximum range;
old evidence decays towards unknown. The obstacle map is the fused grid, median-filtered
against speckle, then dilated by a margin that grows in shallow water (the echosounder's
depth under the boat).

A hit is the near face of something solid, so the cells behind it along the ray are marked
too: `hit_depth_m` of them, or, for what only the sonar sees (a rock under the surface, where
the camera sees open water), as deep as the sonar's patch there is wide across the ray. A
sonar sees only the face turned towards it; a boat passing a shallow rock seen from the
front would otherwise cut across its unseen flank. Taking it to be as deep as it is wide
(up to `grow_max_m`) is the roundness prior of a rock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import ndimage
from skimage.draw import line

__all__ = ["GridParameters", "OccupancyGrid"]

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class GridParameters:
    size_m: float = 40.0
    cell_m: float = 0.5
    max_range_m: float = 20.0
    hit: float = 0.85
    hit_depth_m: float = 1.0  # a hit is the near face of an obstacle at least this deep
    miss: float = 0.4
    clamp: float = 4.0
    free_clamp: float = 1.0  # one sensor's "free" never outvotes another's confirmed hit
    decay_per_s: float = 0.05
    inflate_m: float = 1.0  # the local stack sets it: hull half-diagonal + clearance
    shallow_depth_m: float = 1.5
    shallow_extra_m: float = 1.0
    median_cells: int = 3
    grow: tuple[str, str] | None = ("sonar", "camera")  # (grown sensor, sensor that vetoes)
    grow_max_m: float = 4.0


@dataclass
class OccupancyGrid:
    params: GridParameters = field(default_factory=GridParameters)
    sensors: tuple[str, ...] = ("camera", "sonar")
    centre: tuple[int, int] = (0, 0)  # world cell at the grid's centre
    offset: tuple[float, float] = (0.0, 0.0)  # where cell (0, 0)'s corner is, world metres

    def __post_init__(self) -> None:
        self.n = round(self.params.size_m / self.params.cell_m)
        self.layers: dict[str, Array] = {s: np.zeros((self.n, self.n)) for s in self.sensors}

    # Coordinates: world metres (x east, y north) <-> grid indices (row, col).

    def _cell(self, x: float, y: float) -> tuple[int, int]:
        c = self.params.cell_m
        return math.floor((x - self.offset[0]) / c), math.floor((y - self.offset[1]) / c)

    def shift(self, dx: float, dy: float) -> None:
        """Move everything mapped by (dx, dy) metres: the pose estimate it was placed from
        has just been pulled that far. Exact (no resampling): the cells' corner moves."""
        self.offset = (self.offset[0] + dx, self.offset[1] + dy)

    def index(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) of a world point; may lie outside the grid."""
        cx, cy = self._cell(x, y)
        half = self.n // 2
        return cy - self.centre[1] + half, cx - self.centre[0] + half

    def _inside(self, r: int, c: int) -> bool:
        return 0 <= r < self.n and 0 <= c < self.n

    def follow(self, x: float, y: float) -> None:
        """Keep the grid centred on the boat: scroll by whole cells, forget what falls off."""
        new = self._cell(x, y)
        dx, dy = new[0] - self.centre[0], new[1] - self.centre[1]
        if dx == 0 and dy == 0:
            return
        for name, layer in self.layers.items():
            shifted = np.zeros_like(layer)
            src_r = slice(max(0, dy), self.n + min(0, dy))
            dst_r = slice(max(0, -dy), self.n + min(0, -dy))
            src_c = slice(max(0, dx), self.n + min(0, dx))
            dst_c = slice(max(0, -dx), self.n + min(0, -dx))
            if abs(dx) < self.n and abs(dy) < self.n:
                shifted[dst_r, dst_c] = layer[src_r, src_c]
            self.layers[name] = shifted
        self.centre = new

    def integrate(
        self,
        sensor: str,
        origin: tuple[float, float],
        hits: npt.ArrayLike = (),
        misses: npt.ArrayLike = (),
    ) -> None:
        """Rays from `origin` (world metres) to obstacle `hits` and to `misses` (free ends)."""
        layer = self.layers[sensor]
        p = self.params
        r0, c0 = self.index(*origin)
        hit_cells = np.zeros((self.n, self.n), dtype=bool)
        free_cells = np.zeros((self.n, self.n), dtype=bool)
        for points, is_hit in ((hits, True), (misses, False)):
            for x, y in np.asarray(points, dtype=float).reshape(-1, 2):
                dx, dy = x - origin[0], y - origin[1]
                d = math.hypot(dx, dy)
                if d == 0:
                    continue
                reach = min(d, p.max_range_m)
                end = (origin[0] + dx / d * reach, origin[1] + dy / d * reach)
                r1, c1 = self.index(*end)
                rr, cc = line(r0, c0, r1, c1)  # type: ignore[no-untyped-call]
                keep = (rr >= 0) & (rr < self.n) & (cc >= 0) & (cc < self.n)
                hit_here = is_hit and d <= p.max_range_m
                path = keep.copy()
                if hit_here:
                    path[-1] = False  # the hit cell is not free
                free_cells[rr[path], cc[path]] = True
                if hit_here and self._inside(r1, c1):
                    hit_cells[max(0, r1 - 1) : r1 + 2, max(0, c1 - 1) : c1 + 2] = True
                    depth = self._depth_behind(sensor, r1, c1, dx / d, dy / d)
                    if depth > 0:
                        # What echoed is the near face of something solid: it goes on
                        # behind, out of the sensor's sight.
                        far = d + depth
                        r2, c2 = self.index(origin[0] + dx / d * far, origin[1] + dy / d * far)
                        br, bc = line(r1, c1, r2, c2)  # type: ignore[no-untyped-call]
                        inside = (br >= 0) & (br < self.n) & (bc >= 0) & (bc < self.n)
                        hit_cells[br[inside], bc[inside]] = True
        free_cells &= ~hit_cells
        layer[free_cells] -= p.miss
        layer[hit_cells] += p.hit
        np.clip(layer, -p.free_clamp, p.clamp, out=layer)

    def _depth_behind(self, sensor: str, r: int, c: int, ux: float, uy: float) -> float:
        """How deep behind a hit at cell (r, c), along the ray (ux, uy), to mark it solid."""
        p = self.params
        if p.grow is None or sensor != p.grow[0] or p.grow[1] not in self.layers:
            return p.hit_depth_m
        if self.layers[p.grow[1]][r, c] >= 0:  # the other sensor sees something, or nothing
            return p.hit_depth_m
        patches, _ = ndimage.label(self.layers[sensor] > 0)
        patch = patches[r, c]
        if patch == 0:
            return p.hit_depth_m
        rows, cols = np.nonzero(patches == patch)
        across = (cols * -uy + rows * ux) * p.cell_m  # cell centres on the ray's normal
        width = float(across.max() - across.min()) + p.cell_m
        return min(p.grow_max_m, max(p.hit_depth_m, width))

    def decay(self, dt_s: float) -> None:
        factor = math.exp(-self.params.decay_per_s * dt_s)
        for layer in self.layers.values():
            layer *= factor

    def log_odds(self) -> Array:
        total: Array = sum(self.layers.values(), np.zeros((self.n, self.n)))
        return total

    def probability(self) -> Array:
        out: Array = 1.0 / (1.0 + np.exp(-self.log_odds()))
        return out

    def obstacles(self, depth_m: float | None = None) -> npt.NDArray[np.bool_]:
        """Cells to keep clear of: occupied, de-speckled, inflated (more in shallow water)."""
        p = self.params
        occupied: npt.NDArray[np.bool_] = ndimage.median_filter(
            self.log_odds() > 0, size=p.median_cells
        )
        margin = p.inflate_m + (
            p.shallow_extra_m if depth_m is not None and depth_m < p.shallow_depth_m else 0.0
        )
        cells = math.ceil(margin / p.cell_m)
        if cells == 0 or not occupied.any():
            return occupied
        yy, xx = np.mgrid[-cells : cells + 1, -cells : cells + 1]
        disk = xx**2 + yy**2 <= cells**2
        dilated: npt.NDArray[np.bool_] = ndimage.binary_dilation(occupied, structure=disk)
        return dilated

    def lookup(
        self, mask: npt.NDArray[Any], xy: npt.ArrayLike, outside: Any = False
    ) -> npt.NDArray[Any]:
        """A grid-shaped layer (`mask`) at world points (N x 2); `outside` off the grid."""
        pts = np.asarray(xy, dtype=float).reshape(-1, 2)
        c, half = self.params.cell_m, self.n // 2
        cols = np.floor((pts[:, 0] - self.offset[0]) / c).astype(np.intp) - self.centre[0] + half
        rows = np.floor((pts[:, 1] - self.offset[1]) / c).astype(np.intp) - self.centre[1] + half
        inside = (rows >= 0) & (rows < self.n) & (cols >= 0) & (cols < self.n)
        out = np.full(len(pts), outside, dtype=mask.dtype)
        out[inside] = mask[rows[inside], cols[inside]]
        return out

    def occupied_at(self, xy: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Whether the evidence says occupied at world points (no filter, no inflation)."""
        return self.lookup(self.log_odds() > 0, xy)

    def blocked(self, x: float, y: float, depth_m: float | None = None) -> bool:
        r, c = self.index(x, y)
        return bool(self._inside(r, c) and self.obstacles(depth_m)[r, c])
