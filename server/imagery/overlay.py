"""Map overlays: rasters warped to Web Mercator, written as RGBA PNGs with their WGS84 bounds.

A web map stretches an image overlay linearly between two corners in Web Mercator. A picture
on the UTM analysis grid would be sheared by the grid convergence (tens of metres over a
lake at the edge of a zone), so every overlay is warped to EPSG:3857 first and its bounds are
those of the warped grid.
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import numpy.typing as npt
from rasterio.enums import Resampling
from rasterio.transform import array_bounds
from rasterio.warp import calculate_default_transform, reproject, transform_bounds

from server.imagery.grid import Grid
from server.imagery.scenes import Scene

__all__ = [
    "OVERLAYS_FILE",
    "composite_scenes",
    "read_overlays",
    "true_colour",
    "web_mercator",
    "write_overlays",
]

OVERLAYS_FILE = "overlays.json"
WEB_MERCATOR = "EPSG:3857"
Bounds = list[float]  # west, south, east, north in degrees


def web_mercator(
    bands: npt.NDArray[np.float32], grid: Grid, resampling: Resampling = Resampling.bilinear
) -> tuple[npt.NDArray[np.float32], Bounds]:
    """`bands` (count, height, width) on `grid`, warped to Web Mercator; NaN outside."""
    transform, width, height = calculate_default_transform(
        grid.crs, WEB_MERCATOR, grid.width, grid.height, *grid.bounds
    )
    out = np.full((bands.shape[0], height, width), np.nan, dtype=np.float32)
    reproject(
        source=bands.astype(np.float32),
        destination=out,
        src_transform=grid.transform,
        src_crs=grid.crs,
        src_nodata=np.nan,
        dst_transform=transform,
        dst_crs=WEB_MERCATOR,
        dst_nodata=np.nan,
        resampling=resampling,
    )
    west, south, east, north = transform_bounds(
        WEB_MERCATOR, "EPSG:4326", *array_bounds(height, width, transform)
    )
    return out, [west, south, east, north]


COMPOSITE_SCENES = 9
"""Scenes in the true-colour composite: the clearest ones. A median of nine is a clean picture;
of forty it took 14 s of a 1000 x 1000 px fetch for the same look."""


def composite_scenes(scenes: Sequence[Scene]) -> list[Scene]:
    """The scenes the true-colour composite is made of: the clearest `COMPOSITE_SCENES` of
    those with colour bands."""
    coloured = [s for s in scenes if {"red", "blue"} <= s.colour.keys()]
    return sorted(coloured, key=lambda s: -s.valid_fraction)[:COMPOSITE_SCENES]


def true_colour(scenes: Sequence[Scene]) -> npt.NDArray[np.float32] | None:
    """Per-pixel median of the clear observations of `composite_scenes`, red-green-blue;
    None without colour bands."""
    coloured = composite_scenes(scenes)
    if not coloured:
        return None
    stack = np.stack(
        [np.stack([s.colour["red"], s.green, s.colour["blue"]]) for s in coloured]
    ).astype(np.float32)
    valid = np.stack([s.valid for s in coloured])[:, None, :, :]
    stack[~np.broadcast_to(valid, stack.shape)] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # never-clear pixels stay NaN
        median: npt.NDArray[np.float32] = np.nanmedian(stack, axis=0).astype(np.float32)
    return median


def _water_rgba(probability: npt.NDArray[np.float32]) -> npt.NDArray[np.float64]:
    p = np.nan_to_num(probability, nan=0.0)
    rgba: npt.NDArray[np.float64] = plt.get_cmap("Blues")(0.25 + 0.75 * p)
    rgba[..., 3] = np.where(p > 0.05, 0.35 + 0.5 * p, 0.0)
    return rgba


def _colour_rgba(rgb: npt.NDArray[np.float32]) -> npt.NDArray[np.float64]:
    # Reflectance 0..0.3 to display 0..1 with a mild gamma: the usual Sentinel-2 look.
    shown = np.clip(np.nan_to_num(rgb, nan=0.0) / 0.3, 0.0, 1.0) ** (1 / 1.4)
    alpha = np.isfinite(rgb).all(axis=0).astype(np.float64)
    return np.dstack([shown[0], shown[1], shown[2], alpha])


def _save(rgba: npt.NDArray[np.float64], path: Path) -> None:
    tmp = path.with_name(f".{path.stem}.tmp.png")
    plt.imsave(tmp, np.clip(rgba, 0.0, 1.0))
    os.replace(tmp, path)


INDEX_LAYERS = {
    "ndti": ("turbidity", "YlOrBr", "turbidity (NDTI), seasonal median"),
    "ndci": ("chlorophyll", "Greens", "chlorophyll-a (NDCI), seasonal median"),
}
"""Each water-quality index's layer: its name, Matplotlib colour map and title."""


def _index_rgba(values: npt.NDArray[np.float32], lo: float, hi: float, cmap: str) -> Any:
    t = np.clip((np.nan_to_num(values, nan=lo) - lo) / max(hi - lo, 1e-6), 0.0, 1.0)
    rgba = plt.get_cmap(cmap)(0.15 + 0.85 * t)
    rgba[..., 3] = np.where(np.isfinite(values), 0.85, 0.0)
    return rgba


def write_overlays(
    folder: str | Path,
    probability: npt.NDArray[np.float32],
    grid: Grid,
    scenes: Sequence[Scene] = (),
    indices: dict[str, npt.NDArray[np.float32]] | None = None,
) -> dict[str, Any]:
    """water.png (and truecolour.png when the scenes have colour, turbidity.png and
    chlorophyll.png for the water-quality indices) with overlays.json."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    layers: dict[str, Any] = {}
    warped, bounds = web_mercator(probability[None], grid)
    _save(_water_rgba(warped[0]), out / "water.png")
    layers["water"] = {"file": "water.png", "bounds": bounds, "title": "water probability"}
    rgb = true_colour(scenes)
    if rgb is not None:
        warped_rgb, rgb_bounds = web_mercator(rgb, grid)
        _save(_colour_rgba(warped_rgb), out / "truecolour.png")
        layers["truecolour"] = {
            "file": "truecolour.png",
            "bounds": rgb_bounds,
            "title": f"true colour, median of {len(composite_scenes(scenes))} clear scenes",
        }
    for index, (layer, cmap, title) in INDEX_LAYERS.items():
        values = (indices or {}).get(index)
        if values is None or not np.isfinite(values).any():
            continue
        lo, hi = (float(x) for x in np.nanpercentile(values, [2, 98]))
        warped_index, index_bounds = web_mercator(values[None], grid)
        _save(_index_rgba(warped_index[0], lo, hi, cmap), out / f"{layer}.png")
        layers[layer] = {
            "file": f"{layer}.png",
            "bounds": index_bounds,
            "title": f"{title}: {lo:.2f} pale to {hi:.2f} dark",
            "index": index,
            "range": [round(lo, 4), round(hi, 4)],
        }
    tmp = out / f".{OVERLAYS_FILE}.tmp"
    tmp.write_text(json.dumps(layers, indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, out / OVERLAYS_FILE)
    return layers


def read_overlays(folder: str | Path) -> dict[str, Any]:
    """The layers `write_overlays` left in `folder`; {} when there are none."""
    path = Path(folder) / OVERLAYS_FILE
    if not path.exists():
        return {}
    layers: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    return layers
