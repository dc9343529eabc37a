"""Water indices, per-scene water masks from Gaussian mixtures, and their average over time.

Arrays in, arrays out: no files here. A scene is its reflectance arrays (green and near
infrared, shortwave infrared B11 where the scene has it) and a validity mask (clouds, shadows,
snow and no-data already removed).

With two bands the mask is the mixture's split of NDWI. With SWIR it is joint: NDWI's water
seeds it, and any pixel that NDWI's or MNDWI's mixture (or NDWI > 0) takes for water joins it
when it touches a seed (hysteresis). MNDWI sees coastal, turbid and shallow water that NDWI's
threshold misses; NDWI keeps the narrow channels that a 20 m SWIR band blurs; the contact rule
drops the isolated roofs and roads MNDWI confuses with water.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from server.errors import RasterError

if TYPE_CHECKING:  # scikit-learn costs a second to import: only jobs that mask load it
    from sklearn.mixture import GaussianMixture

__all__ = ["WaterMask", "iou", "mndwi", "ndwi", "scene_water", "water_mask", "water_probability"]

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


def mndwi(green: npt.ArrayLike, swir: npt.ArrayLike) -> FloatArray:
    """Xu's modified NDWI, (green - swir) / (green + swir), with SWIR B11 (Earth Search
    `swir16`); NaN where the sum is not positive."""
    return ndwi(green, swir)


def iou(a: BoolArray, b: BoolArray, where: BoolArray | None = None) -> float:
    """Intersection over union of two masks (over `where` only, when given); 1 when both
    are empty."""
    if where is not None:
        a, b = a & where, b & where
    union = int(np.count_nonzero(a | b))
    return 1.0 if union == 0 else int(np.count_nonzero(a & b)) / union


@dataclass(frozen=True)
class WaterMask:
    """One scene's water mask and how it was decided."""

    water: BoolArray
    valid: BoolArray
    threshold: float
    """NDWI threshold (of the mask's index when it was made from one index)."""
    method: str  # "mixture" or "fallback"; with SWIR, "joint"
    means: tuple[float, float] | None = None
    mndwi_threshold: float | None = None
    """MNDWI's mixture threshold when the scene had SWIR."""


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


def scene_water(
    green: npt.ArrayLike,
    nir: npt.ArrayLike,
    valid: BoolArray | None = None,
    *,
    swir: npt.ArrayLike | None = None,
    seed: int = 0,
) -> WaterMask:
    """One scene's water: NDWI's mixture, joined by MNDWI's where the scene has SWIR.

    Without SWIR this is `water_mask(ndwi(green, nir), valid)`. With it, the water is every
    connected region (8-neighbours) of pixels that either index's mixture, or NDWI > 0,
    calls water and that holds at least one pixel NDWI's mixture calls water. No threshold
    here is fitted to a scene by hand: the mixtures' come from the scene itself.
    """
    normalised = ndwi(green, nir)
    by_ndwi = water_mask(normalised, valid, seed=seed)
    if swir is None:
        return by_ndwi
    index = mndwi(green, swir)
    ok = by_ndwi.valid & np.isfinite(index)
    if not ok.any():
        return by_ndwi
    by_mndwi = water_mask(index, ok, seed=seed)
    # McFeeters' sign rule counts too: greener than near-infrared is water-like.
    signed = by_ndwi.valid & (normalised > FALLBACK_THRESHOLD)
    candidates = by_ndwi.water | by_mndwi.water | signed
    water = _touching(candidates, by_ndwi.water)
    return WaterMask(
        water=water,
        valid=by_ndwi.valid,
        threshold=by_ndwi.threshold,
        method="joint",
        means=by_ndwi.means,
        mndwi_threshold=by_mndwi.threshold,
    )


def _touching(candidates: BoolArray, seeds: BoolArray) -> BoolArray:
    """The connected regions of `candidates` (8-neighbours) that hold a seed: SciPy's
    binary propagation of the seeds inside the candidates."""
    from scipy import ndimage

    touching: BoolArray = ndimage.binary_propagation(
        seeds, structure=np.ones((3, 3), bool), mask=candidates | seeds
    )
    return touching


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
