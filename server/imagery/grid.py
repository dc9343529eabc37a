"""The analysis grid of an area: its local UTM zone at 10 m, snapped to whole pixels."""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from typing import Any

from affine import Affine
from rasterio.crs import CRS
from rasterio.warp import transform as warp_transform
from rasterio.warp import transform_bounds
from shapely.geometry import box, mapping, shape
from shapely.geometry.base import BaseGeometry

from server.errors import ImageryError

__all__ = ["MAX_AREA_KM2", "Grid", "aoi_geometry", "utm_crs"]

MAX_AREA_KM2 = 2500.0
"""Largest area of interest accepted in one request (50 x 50 km)."""


def utm_crs(lon: float, lat: float) -> CRS:
    """The WGS84 UTM zone of a point (EPSG 326xx north, 327xx south)."""
    zone = min(60, max(1, math.floor((lon + 180) / 6) + 1))
    return CRS.from_epsg((32600 if lat >= 0 else 32700) + zone)


def aoi_geometry(aoi: Any, *, need_area: bool = True) -> BaseGeometry:
    """Normalise an area of interest: a (W, S, E, N) bbox, GeoJSON geometry or Feature.

    A search may use a point; a grid needs an area.
    """
    if isinstance(aoi, BaseGeometry):
        geom = aoi
    elif isinstance(aoi, list | tuple) and len(aoi) == 4:
        west, south, east, north = (float(v) for v in aoi)
        if not (-180 <= west < east <= 180 and -90 <= south < north <= 90):
            raise ImageryError(
                f"bbox {list(aoi)}: expected west,south,east,north in degrees with west < east "
                "and south < north"
            )
        geom = box(west, south, east, north)
    elif isinstance(aoi, dict):
        data = aoi.get("geometry", aoi) if aoi.get("type") == "Feature" else aoi
        try:
            geom = shape(data)
        except (KeyError, ValueError, TypeError, AttributeError) as exc:
            raise ImageryError(f"area of interest is not a GeoJSON geometry ({exc})") from None
    else:
        raise ImageryError("area of interest: give a bbox (W,S,E,N) or a GeoJSON polygon")
    if geom.is_empty:
        raise ImageryError("area of interest is empty; give a polygon or a bbox")
    if need_area and geom.area == 0:
        raise ImageryError(
            f"area of interest is a {geom.geom_type.lower()} with no area; give a polygon or a "
            "bbox around the lake"
        )
    return geom


@dataclass(frozen=True)
class Grid:
    """A north-up raster grid: CRS, affine transform and size."""

    crs: CRS
    transform: Affine
    width: int
    height: int

    @classmethod
    def for_area(cls, aoi: Any, resolution_m: float = 10.0) -> Grid:
        """The local UTM grid covering an area of interest (WGS84), snapped to the pixel size."""
        geom = aoi_geometry(aoi)
        centre = geom.centroid
        crs = utm_crs(centre.x, centre.y)
        west, south, east, north = transform_bounds("EPSG:4326", crs, *geom.bounds)
        area_km2 = (east - west) * (north - south) / 1e6
        if area_km2 > MAX_AREA_KM2:
            raise ImageryError(
                f"area of interest is {area_km2:,.0f} km2, more than the limit of "
                f"{MAX_AREA_KM2:,.0f} km2; split it into smaller areas"
            )
        r = resolution_m
        west, south = math.floor(west / r) * r, math.floor(south / r) * r
        east, north = math.ceil(east / r) * r, math.ceil(north / r) * r
        width, height = round((east - west) / r), round((north - south) / r)
        return cls(crs, Affine(r, 0, west, 0, -r, north), width, height)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        t = self.transform
        return (t.c, t.f + t.e * self.height, t.c + t.a * self.width, t.f)

    @property
    def resolution_m(self) -> float:
        return float(self.transform.a)

    @property
    def key(self) -> str:
        """A short stable id of the grid, for cache file names."""
        text = f"{self.crs.to_string()}|{tuple(self.transform)[:6]}|{self.width}x{self.height}"
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    def wgs84_bounds(self) -> tuple[float, float, float, float]:
        west, south, east, north = transform_bounds(self.crs, "EPSG:4326", *self.bounds)
        return float(west), float(south), float(east), float(north)

    def footprint(self) -> dict[str, Any]:
        return dict(mapping(box(*self.wgs84_bounds())))

    def to_pixel(self, lon: float, lat: float) -> tuple[float, float]:
        """(row, col) of a WGS84 point, fractional."""
        (x,), (y,) = warp_transform("EPSG:4326", self.crs, [lon], [lat])
        col, row = ~self.transform @ (x, y)
        return float(row), float(col)

    def to_lonlat(self, rows: Any, cols: Any) -> tuple[list[float], list[float]]:
        """WGS84 lon, lat of pixel centres."""
        xs, ys = self.to_xy(rows, cols)
        lons, lats = warp_transform(self.crs, "EPSG:4326", xs, ys)
        return list(lons), list(lats)

    def to_xy(self, rows: Any, cols: Any) -> tuple[list[float], list[float]]:
        """Map coordinates (metres, the grid's CRS) of pixel centres."""
        xs, ys = [], []
        for r, c in zip(rows, cols, strict=True):
            x, y = self.transform @ (float(c) + 0.5, float(r) + 0.5)
            xs.append(x)
            ys.append(y)
        return xs, ys
