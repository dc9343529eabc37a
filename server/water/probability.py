"""NDWI, per-scene water masks from a Gaussian mixture, and their average over time.

Arrays in, arrays out: no files here. A scene is a pair of reflectance arrays (green, near
infrared) and a validity mask (clouds, shadows, snow and no-data already removed).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from server.errors import RasterError

if TYPE_CHECKING:  # scikit-learn costs a second to import: only jobs that mask load it
    from sklearn.mixture import GaussianMixture

__all__ = ["WaterMask", "ndwi", "water_mask", "water_probability"]

FloatArray = npt.NDArray[np.float32]
BoolArray = npt.NDArray[np.bool_]

FALLBACK_THRESHOLD = 0.0
"""McFeeters' NDWI threshold, used when a scene's histogram has no second mode."""
MIN_SEPARATION = 0.15
"""The two mixture means must be at least this far apart (NDWI units) to be believed."""
WET_MEAN = 0.0
"""The wetter component's mean must reach this NDWI to be taken for water."""
DRY_MEAN = 0.1
"""The drier component's mean must stay below this NDWI to be taken for land."""
SAMPLE_SIZE = 20_000
"""Pixels sampled per scene to fit the mixture: plenty for two Gaussians, fast."""


def ndwi(green: npt.ArrayLike, nir: npt.ArrayLike) -> FloatArray:
    """(green - nir) / (green + nir), NaN where the sum is not positive."""
    g = np.asarray(green, dtype=np.float32)
    n = np.asarray(nir, dtype=np.float32)
    total = g + n
    with np.errstate(divide="ignore", invalid="ignore"):
        index = np.where(total > 0, (g - n) / total, np.nan)
    return index.astype(np.float32)


@dataclass(frozen=True)
class WaterMask:
    """One scene's water mask and how it was decided."""

    water: BoolArray
    valid: BoolArray
    threshold: float
    method: str  # "mixture" or "fallback"
    means: tuple[float, float] | None = None


def water_mask(index: FloatArray, valid: BoolArray | None = None, *, seed: int = 0) -> WaterMask:
    """Water where the NDWI belongs to the wetter of two Gaussian components.

    The mixture's decision boundary is found on a sample of valid pixels. A unimodal scene (all
    water, all land, or means too close) or a degenerate fit falls back to NDWI > 0, so a scene
    where water is a sliver, or absent, still gives a sensible mask.
    """
    from sklearn.mixture import GaussianMixture

    ok = np.isfinite(index) if valid is None else (valid & np.isfinite(index))
    values = index[ok]
    if values.size == 0:
        raise RasterError("no valid pixels in the scene: every pixel is cloud, shadow or no-data")
    rng = np.random.default_rng(seed)
    sample = values if values.size <= SAMPLE_SIZE else rng.choice(values, SAMPLE_SIZE, False)
    threshold, method, means = FALLBACK_THRESHOLD, "fallback", None
    for _ in range(3):
        if sample.size < 50 or float(sample.std()) < 1e-3:
            break
        gmm = GaussianMixture(n_components=2, random_state=seed, reg_covar=1e-4)
        gmm.fit(sample.reshape(-1, 1).astype(np.float64))
        lo, hi = sorted(float(m) for m in gmm.means_.ravel())
        boundary = _boundary(gmm, lo, hi)
        if boundary is None or hi - lo < MIN_SEPARATION:
            break
        if hi < WET_MEAN:
            # Both modes are dry (fields and towns, say): drop the drier one and look again.
            sample = sample[sample > boundary]
            continue
        if lo <= DRY_MEAN:
            threshold, method, means = boundary, "mixture", (lo, hi)
        break
    water = ok & (index > threshold)
    return WaterMask(water=water, valid=ok, threshold=threshold, method=method, means=means)


def _boundary(gmm: GaussianMixture, lo: float, hi: float) -> float | None:
    """The NDWI between the two means where the wetter component becomes more likely."""
    grid = np.linspace(lo, hi, 512).reshape(-1, 1)
    wet = int(np.argmax(gmm.means_.ravel()))
    posterior = gmm.predict_proba(grid)[:, wet]
    crossing = np.flatnonzero(posterior >= 0.5)
    if crossing.size == 0:
        return None
    return float(grid[crossing[0], 0])


def water_probability(
    masks: list[WaterMask],
) -> tuple[FloatArray, npt.NDArray[np.uint16]]:
    """Fraction of valid observations that saw water, and the number of valid observations.

    Pixels never observed get NaN probability and count 0.
    """
    if not masks:
        raise RasterError("no scenes to average: give at least one scene")
    shape = masks[0].water.shape
    wet = np.zeros(shape, dtype=np.float32)
    count = np.zeros(shape, dtype=np.uint16)
    for mask in masks:
        if mask.water.shape != shape:
            raise RasterError(
                f"scene masks differ in shape ({mask.water.shape} vs {shape}); "
                "put every scene on one grid first"
            )
        wet += mask.water
        count += mask.valid
    with np.errstate(divide="ignore", invalid="ignore"):
        probability = np.where(count > 0, wet / count, np.nan).astype(np.float32)
    return probability, count
