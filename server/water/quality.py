"""Water-quality indices from the same Sentinel-2 scenes, and sampling sites spread over them.

Two normalised-difference indices, each over the water of each scene (its own water mask,
clear pixels only), then their per-pixel median over the scenes of the season:

- **NDTI**, the normalised difference turbidity index, (red - green) / (red + green) (B04,
  B03; Lacaux et al. 2007): suspended sediment reddens water, so higher is more turbid;
- **NDCI**, the normalised difference chlorophyll index, (B05 - B04) / (B05 + B04) (Mishra and
  Mishra 2012): chlorophyll-a lifts the red edge over the red, so higher is greener water.
  It needs the red-edge band, which not every catalogue serves.

Both are relative: they rank the lake's water against itself, which is what choosing where to
sample needs; turning them into NTU or ug/L takes in-situ calibration.

Sites are spread over the lake and over the index at once: k-means over the sure water's
pixels in (east, north, index) space, the index scaled so that its spread weighs as much as
the lake's extent. Each site is the water pixel nearest its cluster's centre, at least
`SHORE_PIXELS` from the shore.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import rasterio
from scipy import ndimage
from sklearn.cluster import KMeans

from server.imagery.grid import Grid
from server.imagery.rasters import read_probability, write_bands
from server.imagery.scenes import Scene

__all__ = [
    "INDICES",
    "QUALITY_FILE",
    "Site",
    "seasonal_indices",
    "suggest_sites",
    "write_quality",
]

FloatArray = npt.NDArray[np.float32]

QUALITY_FILE = "water_quality.tif"
INDICES: dict[str, str] = {
    "ndti": "turbidity (NDTI, red vs green)",
    "ndci": "chlorophyll-a (NDCI, red edge vs red)",
}
SURE_WATER = 0.9
"""Sites go where the water probability is at least this (water in nearly every scene)."""
SHORE_PIXELS = 2
"""...and at least this many pixels (20 m at 10 m) from water that is less sure."""
MAX_PIXELS = 40_000
"""k-means runs on at most this many water pixels (an even sample): a second, not ten."""


def _normalised(a: FloatArray, b: FloatArray) -> FloatArray:
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (a - b) / (a + b)
    return np.where(np.isfinite(out), out, np.nan).astype(np.float32)


def _median(stack: list[FloatArray]) -> tuple[FloatArray, npt.NDArray[np.int16]]:
    cube = np.stack(stack)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # pixels never seen stay NaN
        median = np.nanmedian(cube, axis=0).astype(np.float32)
    return median, np.isfinite(cube).sum(axis=0).astype(np.int16)


def seasonal_indices(
    scenes: Sequence[Scene], water: Sequence[npt.NDArray[np.bool_]]
) -> dict[str, FloatArray]:
    """The seasonal median of each index the scenes allow, over each scene's own water;
    with the count of scenes behind each pixel (`<index>_scenes`)."""
    turbidity: list[FloatArray] = []
    chlorophyll: list[FloatArray] = []
    for scene, wet in zip(scenes, water, strict=True):
        red = scene.colour.get("red")
        if red is None:
            continue
        keep = wet & scene.valid
        turbidity.append(np.where(keep, _normalised(red, scene.green), np.nan).astype(np.float32))
        if scene.rededge is not None:
            chlorophyll.append(
                np.where(keep, _normalised(scene.rededge, red), np.nan).astype(np.float32)
            )
    out: dict[str, FloatArray] = {}
    for name, stack in (("ndti", turbidity), ("ndci", chlorophyll)):
        if stack:
            median, count = _median(stack)
            out[name] = median
            out[f"{name}_scenes"] = count.astype(np.float32)
    return out


def write_quality(folder: str | Path, grid: Grid, indices: dict[str, FloatArray]) -> Path | None:
    """water_quality.tif with each index and its scene count; None when no index could be
    made (no red band in any scene)."""
    if not indices:
        return None
    return write_bands(Path(folder) / QUALITY_FILE, grid, indices, nodata=np.nan)


@dataclass(frozen=True)
class Site:
    lon: float
    lat: float
    value: float
    """The index at the site."""
    share: float
    """The fraction of the lake's sure water its cluster stands for."""

    def as_dict(self) -> dict[str, Any]:
        return {
            "lon": round(self.lon, 7),
            "lat": round(self.lat, 7),
            "value": round(self.value, 4),
            "share": round(self.share, 4),
        }


def suggest_sites(
    folder: str | Path, count: int, index: str = "ndti", seed: int = 0
) -> tuple[list[Site], dict[str, float]]:
    """`count` sampling sites over an imagery run's sure water, spread over the lake and the
    index; with the index's 5th, 50th and 95th percentiles over that water.

    `LookupError` when the run has no such index (no red band, or no red edge for NDCI);
    `ValueError` when there is too little sure water for `count` sites."""
    folder = Path(folder)
    path = folder / QUALITY_FILE
    if index not in INDICES:
        raise LookupError(f"index {index!r}: choose one of {', '.join(INDICES)}")
    if not path.exists():
        raise LookupError(
            "this imagery run has no water-quality indices (its scenes had no red band, or it "
            "was fetched before they were made): fetch the imagery again"
        )
    with rasterio.open(path) as src:
        names = list(src.descriptions)
        if index not in names:
            raise LookupError(
                f"this imagery run has no {index.upper()}: its scenes had no red-edge band "
                "(B05); use ndti"
            )
        values = src.read(names.index(index) + 1).astype(np.float32)
    probability, grid = read_probability(folder / "water_probability.tif")
    sure = np.nan_to_num(probability) >= SURE_WATER
    inland = ndimage.binary_erosion(sure, iterations=SHORE_PIXELS) & np.isfinite(values)
    rows, cols = np.nonzero(inland)
    if rows.size < 10 * count:
        raise ValueError(
            f"only {rows.size} pixels of sure water away from the shore: too few for {count} "
            "sites; ask for fewer, or fetch more scenes"
        )
    t = grid.transform
    xs = t.c + t.a * (cols + 0.5)  # north-up grids (read_probability refuses rotated ones)
    ys = t.f + t.e * (rows + 0.5)
    v = values[rows, cols].astype(np.float64)
    spread = float(np.std(v)) or 1.0
    extent = float(np.hypot(np.std(xs), np.std(ys))) or 1.0
    features = np.column_stack([xs / extent, ys / extent, v / spread])
    step = max(1, rows.size // MAX_PIXELS)
    sample = features[::step]
    model = KMeans(n_clusters=count, n_init=4, random_state=seed).fit(sample)
    labels = model.predict(features)
    sites = []
    for k, centre in enumerate(model.cluster_centers_):
        members = np.flatnonzero(labels == k)
        nearest = members[np.argmin(((features[members] - centre) ** 2).sum(axis=1))]
        lon, lat = grid.to_lonlat([rows[nearest]], [cols[nearest]])
        sites.append(Site(float(lon[0]), float(lat[0]), float(v[nearest]), members.size / v.size))
    sites.sort(key=lambda s: -s.value)
    percentiles = dict(
        zip(("p5", "p50", "p95"), (float(x) for x in np.percentile(v, [5, 50, 95])), strict=True)
    )
    return sites, percentiles
