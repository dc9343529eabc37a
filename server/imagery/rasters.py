"""GeoTIFF in and out for scenes and water-probability rasters, with errors that name the fix."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import rasterio
from rasterio.enums import Resampling
from rasterio.errors import RasterioIOError
from rasterio.vrt import WarpedVRT

from server.errors import RasterError
from server.imagery.grid import Grid

__all__ = ["read_bands", "read_onto", "read_probability", "write_bands", "write_probability"]


def _open(path: str | Path) -> Any:
    try:
        return rasterio.open(path)
    except RasterioIOError as exc:
        if not Path(path).exists():
            raise RasterError(f"{path}: no such raster file") from None
        raise RasterError(f"{path}: not a readable raster ({exc})") from None


def read_onto(
    href: str | Path, grid: Grid, resampling: Resampling, nodata: float | None = None
) -> npt.NDArray[Any]:
    """The first band of a raster on any grid and CRS, warped onto `grid` (rasterio's
    `WarpedVRT`: only the blocks over the grid are read, so a remote COG is fetched by its
    window). Raises rasterio's `RasterioIOError`; callers say what the file was for."""
    with (
        rasterio.open(href) as src,
        WarpedVRT(
            src,
            crs=grid.crs,
            transform=grid.transform,
            width=grid.width,
            height=grid.height,
            resampling=resampling,
            nodata=nodata,
        ) as vrt,
    ):
        data: npt.NDArray[Any] = vrt.read(1)
        return data


def read_bands(
    path: str | Path, bands: dict[str, int]
) -> tuple[dict[str, npt.NDArray[np.float32]], npt.NDArray[np.bool_], Grid]:
    """Read named 1-based bands of a multi-band scene as float32, with its grid.

    Returns the bands, a validity mask (not nodata, finite, positive) and the grid.
    """
    with _open(path) as src:
        for name, index in bands.items():
            if not 1 <= index <= src.count:
                raise RasterError(
                    f"{path} has {src.count} band{'s' if src.count != 1 else ''}; "
                    f"--{name}-band {index} does not exist (bands are numbered from 1)"
                )
        if src.crs is None:
            raise RasterError(f"{path} has no coordinate reference system; georeference it")
        if abs(src.transform.b) > 1e-9 or abs(src.transform.d) > 1e-9:
            raise RasterError(f"{path} is rotated; warp it north-up first (gdalwarp)")
        grid = Grid(src.crs, src.transform, src.width, src.height)
        out: dict[str, npt.NDArray[np.float32]] = {}
        valid = np.ones((src.height, src.width), dtype=bool)
        for name, index in bands.items():
            data = src.read(index).astype(np.float32)
            nodata = src.nodatavals[index - 1]
            if nodata is not None and np.isfinite(nodata):
                valid &= data != nodata
            valid &= np.isfinite(data) & (data > 0)
            out[name] = data
    return out, valid, grid


_COMPRESSION: dict[str, dict[str, Any]] = {
    "deflate": {"compress": "deflate"},
    "zstd": {"compress": "zstd", "zstd_level": 1},
}


def write_bands(
    path: str | Path,
    grid: Grid,
    bands: dict[str, npt.NDArray[Any]],
    *,
    nodata: float | None = None,
    compress: Literal["deflate", "zstd"] = "deflate",
) -> Path:
    """A tiled, compressed float32 GeoTIFF of named bands on the grid.

    Deflate, which every GeoTIFF reader opens, for files people take away; Zstandard at its
    fastest for the project's own caches: as small on reflectances and seven times faster to
    write (a 1000 x 1000 px scene of 7 bands: 0.13 s against 0.93 s).
    Written to a temporary name and renamed, so a crash leaves no half-written file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with rasterio.open(
        tmp,
        "w",
        driver="GTiff",
        width=grid.width,
        height=grid.height,
        count=len(bands),
        dtype="float32",
        crs=grid.crs,
        transform=grid.transform,
        nodata=nodata,
        tiled=True,
        **_COMPRESSION[compress],
    ) as dst:
        for index, (name, data) in enumerate(bands.items(), start=1):
            dst.write(data.astype(np.float32), index)
            dst.set_band_description(index, name)
    os.replace(tmp, path)
    return path


def write_probability(
    path: str | Path,
    probability: npt.NDArray[np.float32],
    grid: Grid,
    count: npt.NDArray[np.uint16] | None = None,
) -> Path:
    """Water probability (band 1) and the number of valid observations (band 2)."""
    bands: dict[str, npt.NDArray[Any]] = {"water_probability": probability}
    if count is not None:
        bands["valid_observations"] = count
    return write_bands(path, grid, bands, nodata=np.nan)


def read_probability(path: str | Path) -> tuple[npt.NDArray[np.float32], Grid]:
    """Band 1 of a water-probability GeoTIFF and its grid."""
    with _open(path) as src:
        if src.crs is None:
            raise RasterError(f"{path} has no coordinate reference system")
        data = src.read(1).astype(np.float32)
        grid = Grid(src.crs, src.transform, src.width, src.height)
    finite = data[np.isfinite(data)]
    if finite.size == 0:
        raise RasterError(f"{path}: no valid pixels (every value is no-data)")
    if finite.min() < 0 or finite.max() > 1:
        raise RasterError(
            f"{path}: values run from {finite.min():.3g} to {finite.max():.3g}; a water "
            "probability raster holds values in [0, 1] (make one with `voyageur lake mask`)"
        )
    return data, grid
