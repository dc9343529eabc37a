"""Curvilinear coordinates along a polyline: arc length p and lateral offset q (left +).

The local planner samples and connects states in (p, q), where "stay on the global path"
is simply q = 0, and maps them to the plane (x east, y north) only to check collisions and to
hand the path to the controller.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

__all__ = ["Curvilinear"]

Array = npt.NDArray[np.float64]


class Curvilinear:
    def __init__(self, path: Sequence[tuple[float, float]]) -> None:
        pts = np.asarray(path, dtype=float).reshape(-1, 2)
        if len(pts) >= 2:
            keep = np.concatenate([[True], np.hypot(*np.diff(pts, axis=0).T) > 1e-9])
            pts = pts[keep]
        if len(pts) < 2:
            raise ValueError(
                f"a curvilinear frame needs a path of at least two distinct points; got {len(pts)}"
            )
        seg = np.diff(pts, axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        self.points = pts
        self.tangents = seg / lengths[:, None]
        self.normals = np.column_stack([-self.tangents[:, 1], self.tangents[:, 0]])
        self.s = np.concatenate([[0.0], np.cumsum(lengths)])
        self.length = float(self.s[-1])

    def _segment(self, p: Array) -> npt.NDArray[np.intp]:
        idx: npt.NDArray[np.intp] = np.clip(
            np.searchsorted(self.s, p, side="right") - 1, 0, len(self.tangents) - 1
        )
        return idx

    def to_xy(self, p: npt.ArrayLike, q: npt.ArrayLike) -> Array:
        """Points (..., 2) in the plane; beyond either end the end segments are extended."""
        p, q = np.asarray(p, dtype=float), np.asarray(q, dtype=float)
        i = self._segment(p)
        along = (p - self.s[i])[..., None]
        out: Array = self.points[i] + self.tangents[i] * along + self.normals[i] * q[..., None]
        return out

    def to_pq(self, x: float, y: float) -> tuple[float, float]:
        """Arc length and signed offset of the path point nearest (x, y)."""
        here = np.array([x, y])
        d = here - self.points[:-1]
        seg_len = np.diff(self.s)
        t = np.clip((d * self.tangents).sum(axis=1), 0.0, seg_len)
        foot = self.points[:-1] + self.tangents * t[:, None]
        dist = np.hypot(*(here - foot).T)
        k = int(np.argmin(dist))
        p = float(self.s[k] + t[k])
        offset = here - foot[k]
        q = float(offset @ self.normals[k])
        if abs(q) < dist[k] - 1e-6:  # beyond a corner's apex: use the distance, signed
            q = float(np.copysign(dist[k], q if q != 0 else 1.0))
        return p, q
