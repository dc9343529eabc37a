"""Simulated Ping360 scans: one beam's echo intensities, with ring-down and acoustic shadows.

A beam from the boat along a bearing meets obstacles as circles: a solid one (rock, log)
returns a strong echo and shadows everything behind it; a soft one (weeds) echoes weakly over
its depth and casts no shadow. The background (reverberation, the bottom) is exponential,
as speckle is.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from onboard.sim.world import Obstacle

__all__ = ["ping360_scan"]


def _entry(x: float, y: float, heading: float, o: Obstacle) -> tuple[float, float] | None:
    """Ranges where the beam enters and leaves a circle, or None if it misses."""
    dx, dy = math.cos(heading), math.sin(heading)
    fx, fy = x - o.x, y - o.y
    b = fx * dx + fy * dy
    c = fx * fx + fy * fy - o.radius_m**2
    disc = b * b - c
    if disc < 0:
        return None
    root = math.sqrt(disc)
    near, far = -b - root, -b + root
    if far < 0:
        return None
    return max(near, 0.0), far


def ping360_scan(
    x: float,
    y: float,
    bearing_rad: float,
    obstacles: Sequence[Obstacle],
    rng: np.random.Generator,
    *,
    max_range_m: float = 20.0,
    samples: int = 400,
) -> npt.NDArray[np.float64]:
    r = (np.arange(samples) + 0.5) * max_range_m / samples
    # Reverberation and the lake bottom echo everywhere in a shallow lake (well above the
    # shadow threshold); only a solid object hides them.
    profile = rng.exponential(12.0, samples)
    profile += 180.0 * np.exp(-r / 0.6)  # ring-down of the transducer
    hits = []
    for o in obstacles:
        span = _entry(x, y, bearing_rad, o)
        if span is not None and span[0] < max_range_m:
            hits.append((span, o))
    shadow_from = math.inf
    for (near, far), o in sorted(hits, key=lambda h: h[0][0]):
        if near >= shadow_from:
            break
        if o.kind == "weeds":
            band = (r >= near) & (r <= far)
            profile[band] += rng.normal(60.0, 15.0, int(band.sum())).clip(0)
            continue
        profile += 130.0 * np.exp(-0.5 * ((r - near) / 0.4) ** 2)  # pulse length and beam width
        shadow_from = near + 0.4
    profile[r > shadow_from] *= 0.15
    out: npt.NDArray[np.float64] = np.clip(profile, 0, 255)
    return out
