"""The waterline: where the water ends in each image column, steady over time, in 3-D.

Seed paper Section V-B2, step by step:

1. per column, scan up from the bottom of the water mask to the first pixel whose next
   `s = 5` pixels are all non-water: the waterline's row in that column;
2. a RANSAC spatial filter over the columns (lines fitted with squared loss to windows of
   columns, scikit-learn's `RANSACRegressor`); columns it calls outliers take the row of
   the nearest inlier column;
3. a linear Kalman filter per column over time, whose chi-square gate drops a measurement
   that jumps too far from the prediction (five such frames running and the column starts
   afresh from the measurement: the waterline really moved);
4. projection to 3-D: with a depth image and the camera intrinsics, or, without depth, by
   intersecting the pixel's ray with the water plane (camera height and pitch). A waterline
   at (or above) the horizon means open water: no obstacle along that column.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from sklearn.linear_model import LinearRegression, RANSACRegressor

__all__ = [
    "CameraIntrinsics",
    "WaterlineTracker",
    "project_on_water",
    "project_with_depth",
    "ransac_filter",
    "waterline_rows",
]

Array = npt.NDArray[np.float64]
CHI2_1DOF_99 = 6.635  # 99th percentile of chi-square with one degree of freedom


def waterline_rows(water: npt.NDArray[np.bool_], s: int = 5) -> npt.NDArray[np.int64]:
    """Row of the waterline in each column: the topmost water pixel of the run that starts
    at the bottom, ending where `s` non-water pixels follow. 0 when the water reaches the
    top of the image; the bottom row + 1 when the column's bottom pixel is not water."""
    h, w = water.shape
    dry = ~water[::-1]  # row 0 is now the bottom of the image
    # run[k] = number of consecutive dry pixels starting at k, going up (capped at s).
    run = np.zeros((h + s, w), dtype=np.int64)
    for k in range(h - 1, -1, -1):
        run[k] = np.where(dry[k], np.minimum(run[k + 1] + 1, s), 0)
    stop = run[:h] >= s
    any_stop = stop.any(axis=0)
    first = np.where(any_stop, stop.argmax(axis=0), h)  # first dry run of s, from the bottom
    rows: npt.NDArray[np.int64] = (h - first).astype(np.int64)  # the pixel just below it
    return np.clip(rows, 0, h)


def ransac_filter(
    rows: npt.ArrayLike,
    window: int = 64,
    threshold_px: float = 15.0,
    seed: int = 0,
    stride: int = 2,
    trials: int = 15,
) -> tuple[Array, npt.NDArray[np.bool_]]:
    """Rows with spatial outliers replaced by the nearest inlier column's row; the inlier
    mask. A line is fitted by RANSAC (squared loss) to each `window` columns (every
    `stride`-th), so that a waterline stepping up along a moored boat is followed while a
    column that spikes alone (glare, a wave crest) is not."""
    y = np.asarray(rows, dtype=float)
    u = np.arange(len(y), dtype=float)
    inliers = np.ones(len(y), dtype=bool)
    for lo in range(0, len(y), window):
        hi = min(len(y), lo + window)
        xs, ys = u[lo:hi, None], y[lo:hi]
        if hi - lo < 4 or np.ptp(ys) <= threshold_px:
            continue  # flat enough: nothing to reject
        model = RANSACRegressor(
            LinearRegression(),
            residual_threshold=threshold_px,
            loss="squared_error",
            random_state=seed,
            min_samples=2,
            max_trials=trials,
        )
        try:
            model.fit(xs[::stride], ys[::stride])
        except ValueError:  # no consensus: keep the measurements
            continue
        inliers[lo:hi] = np.abs(model.predict(xs) - ys) <= threshold_px
    if not inliers.any():
        return y, inliers
    good = np.flatnonzero(inliers)
    nearest = good[np.clip(np.searchsorted(good, np.arange(len(y))), 0, len(good) - 1)]
    before = good[np.clip(np.searchsorted(good, np.arange(len(y))) - 1, 0, len(good) - 1)]
    pick = np.where(
        np.abs(before - np.arange(len(y))) < np.abs(nearest - np.arange(len(y))), before, nearest
    )
    out: Array = y[pick]
    return out, inliers


@dataclass
class WaterlineTracker:
    """One constant-position Kalman filter per column, gated by chi-square."""

    process_var: float = 4.0  # px^2 per frame
    measurement_var: float = 25.0  # px^2
    gate: float = CHI2_1DOF_99
    s: int = 5
    reset_after: int = 5  # a column gated out this many frames running starts afresh
    rows: Array | None = None
    var: Array | None = None
    rejected: int = field(default=0)
    _misses: npt.NDArray[np.int64] | None = None

    def update(self, water: npt.NDArray[np.bool_]) -> Array:
        """Feed one frame's water mask; the filtered waterline rows."""
        raw = waterline_rows(water, self.s).astype(float)
        measured, _ = ransac_filter(raw)
        if (
            self.rows is None
            or self.var is None
            or self._misses is None
            or len(self.rows) != len(measured)
        ):
            self.rows, self.var = measured.copy(), np.full(len(measured), self.measurement_var)
            self._misses = np.zeros(len(measured), dtype=np.int64)
            return self.rows.copy()
        var = self.var + self.process_var
        innovation = measured - self.rows
        s = var + self.measurement_var
        accept = innovation**2 / s <= self.gate
        gain = np.where(accept, var / s, 0.0)
        self.rows = self.rows + gain * innovation
        self.var = (1.0 - gain) * var
        self.rejected += int((~accept).sum())
        # A waterline that truly moved (an obstacle came into view) fails the gate frame
        # after frame: believe it once it has persisted.
        self._misses = np.where(accept, 0, self._misses + 1)
        stale = self._misses >= self.reset_after
        self.rows[stale] = measured[stale]
        self.var[stale] = self.measurement_var
        self._misses[stale] = 0
        return self.rows.copy()


@dataclass(frozen=True)
class CameraIntrinsics:
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_rad: float) -> CameraIntrinsics:
        f = width / 2 / math.tan(hfov_rad / 2)
        return cls(f, f, width / 2, height / 2)


def project_with_depth(
    rows: npt.ArrayLike,
    depth: npt.NDArray[np.floating[Any]],
    k: CameraIntrinsics,
    max_range_m: float = 20.0,
) -> tuple[Array, npt.NDArray[np.bool_]]:
    """Camera-frame points (x right, y down, z ahead) of the waterline pixels, from a depth
    image (metres along z); the mask of columns with an obstacle within range."""
    r = np.clip(np.round(np.asarray(rows, dtype=float)).astype(int), 0, depth.shape[0] - 1)
    cols = np.arange(len(r))
    z = depth[r, cols]
    pts = np.column_stack([(cols - k.cx) / k.fx * z, (r - k.cy) / k.fy * z, z])
    obstacle = np.isfinite(z) & (z > 0) & (z <= max_range_m)
    return pts, obstacle


def project_on_water(
    rows: npt.ArrayLike,
    k: CameraIntrinsics,
    height_m: float,
    pitch_rad: float = 0.0,
    max_range_m: float = 20.0,
) -> tuple[Array, npt.NDArray[np.bool_]]:
    """Without depth: each waterline pixel's ray meets the water plane `height_m` below the
    camera (pitched down by `pitch_rad`). Boat-frame points (x ahead, y left); a waterline
    at or above the horizon, or beyond range, is open water (mask False)."""
    r = np.asarray(rows, dtype=float)
    cols = np.arange(len(r), dtype=float)
    # Ray in camera frame (x right, y down, z ahead), then pitched into the boat's frame.
    dx, dy = (cols - k.cx) / k.fx, (r - k.cy) / k.fy
    down = dy * math.cos(pitch_rad) + math.sin(pitch_rad)
    ahead = math.cos(pitch_rad) - dy * math.sin(pitch_rad)
    below_horizon = down > 1e-6
    t = np.where(below_horizon, height_m / np.where(below_horizon, down, 1.0), np.inf)
    x, y = t * ahead, -t * dx
    obstacle = below_horizon & (np.hypot(x, y) <= max_range_m)
    return np.column_stack([x, y]), obstacle
