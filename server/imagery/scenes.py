"""Reading scenes onto the analysis grid: windowed COG reads, scale/offset, SCL masking, cache.

Only the window of the area is read from each asset (rasterio's `WarpedVRT` reprojects on the
fly, so a remote COG is fetched by the blocks that cover the area). Reflectances get their
`raster:bands` scale and offset; the offset is checked against the processing baseline and the
data, since item metadata sometimes states it wrongly. What was read is cached on disk as a
GeoTIFF with a JSON sidecar of its provenance.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pystac
import rasterio
from rasterio.enums import Resampling
from rasterio.errors import RasterioIOError

from server.errors import ImageryError
from server.imagery.grid import Grid
from server.imagery.rasters import read_onto, write_bands

__all__ = [
    "COLOUR_BANDS",
    "INVALID_SCL",
    "REDEDGE_BAND",
    "SCL_WATER",
    "SWIR_BAND",
    "Scene",
    "SceneCache",
    "read_scene",
    "reflectance_offset",
]

log = logging.getLogger(__name__)

COLOUR_BANDS = ("red", "blue")
"""Read when an item has them, for the true-colour composite of the map (green is read anyway)."""

SWIR_BAND = "swir16"
"""Earth Search's asset for B11 (1.6 um, 20 m): read when an item has it, for MNDWI."""

REDEDGE_BAND = "rededge1"
"""Earth Search's asset for B05 (705 nm, 20 m): read when an item has it, for NDCI
(chlorophyll-a)."""

SCL_WATER = 6
"""SCL's water class: kept beside the mask as the processor's own opinion, to score ours."""

INVALID_SCL = frozenset({0, 1, 2, 3, 8, 9, 10, 11})
"""SCL classes that hide the surface: no data, saturated, dark/shadow, cloud shadow, clouds
(medium, high), thin cirrus, snow and ice."""

FloatArray = npt.NDArray[np.float32]


@dataclass
class Scene:
    """One scene on the analysis grid: reflectances, the valid mask and where they came from."""

    id: str
    datetime: str
    green: FloatArray
    nir: FloatArray
    valid: npt.NDArray[np.bool_]
    provenance: dict[str, Any]
    colour: dict[str, FloatArray] = field(default_factory=dict)
    """Red and blue reflectances, when the item has them."""
    swir: FloatArray | None = None
    """SWIR B11 reflectance, when the item has it."""
    rededge: FloatArray | None = None
    """Red-edge B05 reflectance, when the item has it."""
    scl_water: npt.NDArray[np.bool_] | None = None
    """Where SCL says water (class 6)."""

    @property
    def valid_fraction(self) -> float:
        return float(self.valid.mean()) if self.valid.size else 0.0


def _href(item: pystac.Item, key: str) -> str:
    asset = item.assets.get(key)
    if asset is None:
        raise ImageryError(
            f"scene {item.id} has no '{key}' asset (has: {', '.join(sorted(item.assets))})"
        )
    href = asset.get_absolute_href() or asset.href
    if href.startswith(("http://", "https://")):
        return "/vsicurl/" + href
    return href


def _band_info(item: pystac.Item, key: str) -> dict[str, Any]:
    bands = item.assets[key].extra_fields.get("raster:bands") or [{}]
    return dict(bands[0])


def reflectance_offset(item: pystac.Item, key: str, dn: FloatArray, scale: float) -> float:
    """The additive offset to apply to a reflectance asset.

    Processing baseline 04.00 (January 2022) added a -1000 DN offset to L2A reflectances.
    Items state an offset, but not always correctly; the baseline, when the item has it,
    decides; otherwise a stated offset that would make most dark pixels negative is dropped.
    """
    stated = float(_band_info(item, key).get("offset", 0.0))
    baseline = item.properties.get("s2:processing_baseline")
    if baseline is not None:
        try:
            return -0.1 if float(baseline) >= 4.0 else 0.0
        except ValueError:
            pass
    if stated < 0:
        positive = dn[dn > 0]
        if positive.size and np.percentile(positive, 5) * scale + stated < -0.02:
            log.info(
                "%s %s: stated offset %s makes dark pixels negative; ignoring it",
                item.id,
                key,
                stated,
            )
            return 0.0
    return stated


def _read(href: str, grid: Grid, resampling: Resampling) -> npt.NDArray[Any]:
    try:
        return read_onto(href, grid, resampling, nodata=0)
    except RasterioIOError as exc:
        raise ImageryError(f"cannot read {href} ({exc})") from None


def read_scene(item: pystac.Item, grid: Grid) -> Scene:
    """Read green, NIR, SCL (and SWIR, red edge, red and blue when present) onto the grid,
    masked and scaled."""
    began = time.perf_counter()
    bands: dict[str, FloatArray] = {}
    offsets: dict[str, float] = {}
    optional = (SWIR_BAND, REDEDGE_BAND, *COLOUR_BANDS)
    keys = ["green", "nir", *(k for k in optional if k in item.assets)]
    for key in keys:
        dn = _read(_href(item, key), grid, Resampling.bilinear).astype(np.float32)
        scale = float(_band_info(item, key).get("scale", 1.0))
        offsets[key] = reflectance_offset(item, key, dn, scale)
        refl = dn * scale + offsets[key]
        refl[dn == 0] = np.nan
        bands[key] = refl.astype(np.float32)
    scl = _read(_href(item, "scl"), grid, Resampling.nearest)
    valid = (
        ~np.isin(scl, list(INVALID_SCL)) & np.isfinite(bands["green"]) & np.isfinite(bands["nir"])
    )
    return Scene(
        id=item.id,
        datetime=item.datetime.isoformat() if item.datetime else "",
        green=bands["green"],
        nir=bands["nir"],
        valid=valid,
        colour={k: bands[k] for k in COLOUR_BANDS if k in bands},
        swir=bands.get(SWIR_BAND),
        rededge=bands.get(REDEDGE_BAND),
        scl_water=scl == SCL_WATER,
        provenance={
            "item": item.id,
            "collection": item.collection_id,
            "datetime": item.datetime.isoformat() if item.datetime else None,
            "cloud_cover": item.properties.get("eo:cloud_cover"),
            "assets": {k: item.assets[k].href for k in (*keys, "scl")},
            "offsets": offsets,
            "grid": {
                "crs": grid.crs.to_string(),
                "transform": list(grid.transform)[:6],
                "width": grid.width,
                "height": grid.height,
            },
            "read_seconds": round(time.perf_counter() - began, 3),
        },
    )


class SceneCache:
    """Scenes already read, one GeoTIFF of named bands and a JSON sidecar per scene and grid.

    Writes go to a temporary name and are renamed into place, so a crash never leaves a
    half-written scene that a later run would trust.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)

    def _paths(self, item_id: str, grid: Grid) -> tuple[Path, Path]:
        stem = f"{item_id}_{grid.key}"
        return self.root / f"{stem}.tif", self.root / f"{stem}.json"

    def get(self, item_id: str, grid: Grid) -> Scene | None:
        tif, meta = self._paths(item_id, grid)
        if not (tif.exists() and meta.exists()):
            return None
        provenance = json.loads(meta.read_text(encoding="utf-8"))
        with rasterio.open(tif) as src:
            bands = {name: src.read(i) for i, name in enumerate(src.descriptions, start=1)}
        return Scene(
            item_id,
            provenance.get("datetime") or "",
            bands["green"],
            bands["nir"],
            bands["valid"].astype(bool),
            provenance,
            colour={k: bands[k] for k in COLOUR_BANDS if k in bands},
            swir=bands.get(SWIR_BAND),
            rededge=bands.get(REDEDGE_BAND),
            scl_water=bands["scl_water"].astype(bool) if "scl_water" in bands else None,
        )

    def put(self, scene: Scene, grid: Grid) -> None:
        tif, meta = self._paths(scene.id, grid)
        named = {"green": scene.green, "nir": scene.nir, "valid": scene.valid, **scene.colour}
        if scene.swir is not None:
            named[SWIR_BAND] = scene.swir
        if scene.rededge is not None:
            named[REDEDGE_BAND] = scene.rededge
        if scene.scl_water is not None:
            named["scl_water"] = scene.scl_water
        write_bands(tif, grid, named, compress="zstd")
        meta_tmp = meta.with_suffix(".tmp")
        meta_tmp.write_text(json.dumps(scene.provenance, indent=1), encoding="utf-8")
        os.replace(meta_tmp, meta)

    def read(self, item: pystac.Item, grid: Grid) -> tuple[Scene, bool]:
        """The scene from the cache, or read and cached; True when it came from the cache."""
        cached = self.get(item.id, grid)
        if cached is not None:
            return cached, True
        scene = read_scene(item, grid)
        self.put(scene, grid)
        return scene, False


def read_scenes(
    items: Iterable[pystac.Item],
    grid: Grid,
    cache: SceneCache | None = None,
    *,
    min_valid_fraction: float = 0.5,
    progress: Any = None,
) -> tuple[list[Scene], list[dict[str, Any]]]:
    """Read every item; drop scenes whose area is mostly cloud or no-data (reported)."""
    kept: list[Scene] = []
    dropped: list[dict[str, Any]] = []
    for item in items:
        scene, _ = cache.read(item, grid) if cache is not None else (read_scene(item, grid), False)
        if scene.valid_fraction < min_valid_fraction:
            dropped.append(
                {
                    "item": item.id,
                    "valid_fraction": round(scene.valid_fraction, 3),
                    "reason": f"less than {min_valid_fraction:.0%} of the area is clear",
                }
            )
        else:
            kept.append(scene)
        if progress is not None:
            progress(item.id)
    return kept, dropped


__all__ += ["read_scenes"]
