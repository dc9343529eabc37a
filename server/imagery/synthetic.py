"""Synthetic lakes as real Sentinel-2-like scenes: GeoTIFF assets in a static STAC catalogue.

The lake has a wide open basin (windy water), an island, a second basin joined by a narrow
strait whose water comes and goes between scenes, and a shallow bay that is water only some of
the time. Some scenes carry clouds and their shadows (with SCL classes), one is mostly cloud.
Half the scenes follow processing baseline 05.00 (reflectance offset -0.1), the others 03.00
with the offset wrongly stated in their metadata. The ground truth is written beside the
catalogue, so tests can check what the pipeline finds.
"""

from __future__ import annotations

import datetime as dt
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pystac
import rasterio
from affine import Affine
from rasterio.crs import CRS
from rasterio.features import rasterize
from rasterio.warp import transform as warp_transform
from rasterio.warp import transform_bounds, transform_geom
from scipy import ndimage
from shapely.geometry import mapping, shape
from shapely.geometry.base import BaseGeometry

from server.imagery.grid import Grid, utm_crs

__all__ = ["OutlineLake", "SyntheticLake", "write_outline_lake", "write_synthetic_lake"]

SCALE = 0.0001


@dataclass(frozen=True)
class SyntheticLake:
    """Where the catalogue is, and the truth about the lake it shows."""

    catalog: Path
    truth: dict[str, Any]

    def lonlat(self, row: float, col: float) -> list[float]:
        """WGS84 lon, lat of the centre of the lake's pixel (row, col)."""
        grid = self.truth["grid"]
        x, y = Affine(*grid["transform"]) @ (col + 0.5, row + 0.5)
        (lon,), (lat,) = warp_transform(grid["crs"], "EPSG:4326", [x], [y])
        return [round(lon, 7), round(lat, 7)]


# Where the targets lie (row, col on a 400-pixel lake). With the canal, four spread over both
# basins: here whether the strait is dry decides the order of visits, and PCCTP sails about 5 %
# less than the best baseline (optimistic TSP), the kind of margin of the seed paper's Fig. 8.
TARGETS = ((80, 140), (200, 345), (200, 60))
INFLOW = (95, 75)  # (row, col): where a turbid river comes into the main basin
BLOOM = (200, 350)  # the middle of an algal bloom in the second basin
CANAL_TARGETS = ((248, 369), (165, 365), (92, 167), (333, 193))


def _ellipse(rr: Any, cc: Any, r0: float, c0: float, a: float, b: float) -> Any:
    return ((rr - r0) / a) ** 2 + ((cc - c0) / b) ** 2 <= 1.0


def _channel(rr: Any, cc: Any, points: list[tuple[float, float]], half_width: float) -> Any:
    """Pixels within `half_width` of a polyline through (row, col) points."""
    near = np.zeros(rr.shape, dtype=bool)
    for (r0, c0), (r1, c1) in itertools.pairwise(points):
        dr, dc = r1 - r0, c1 - c0
        t = np.clip(((rr - r0) * dr + (cc - c0) * dc) / (dr * dr + dc * dc), 0.0, 1.0)
        near |= np.hypot(rr - (r0 + t * dr), cc - (c0 + t * dc)) <= half_width
    return near


def _layout(size: int, canal: bool = False) -> dict[str, npt.NDArray[np.bool_]]:
    """Boolean maps of the lake's parts on a size x size grid (rows, cols). With `canal`, a
    narrow channel of sure water round the north joins the basins: the long way when the strait
    is dry."""
    rr, cc = np.mgrid[0:size, 0:size].astype(float)
    s = size / 400.0
    main = _ellipse(rr, cc, 200 * s, 140 * s, 150 * s, 110 * s)
    island = _ellipse(rr, cc, 150 * s, 120 * s, 22 * s, 22 * s)
    second = _ellipse(rr, cc, 200 * s, 335 * s, 70 * s, 40 * s)
    # The strait: a thin channel between the basins at row ~200.
    strait = (np.abs(rr - 200 * s) <= 1.5) & (cc >= 240 * s) & (cc <= 300 * s) & ~main & ~second
    bay = _ellipse(rr, cc, 330 * s, 200 * s, 25 * s, 30 * s) & ~main
    if canal:
        way = [(110 * s, 210 * s), (55 * s, 250 * s), (60 * s, 310 * s), (140 * s, 335 * s)]
        main = main | (_channel(rr, cc, way, 3.0 * s) & ~island)
    return {
        "main": main & ~island,
        "island": island,
        "second": second,
        "strait": strait,
        "bay": bay,
    }


def write_synthetic_lake(
    out_dir: str | Path,
    *,
    size: int = 400,
    scenes: int = 12,
    strait_water_fraction: float = 0.6,
    bay_water_fraction: float = 0.7,
    centre_lonlat: tuple[float, float] = (7.05, 46.2),
    seed: int = 0,
    canal: bool = False,
) -> SyntheticLake:
    """Write the lake's scenes and catalogue under `out_dir`; 10 m pixels, UTM 32N. With
    `canal`, a sure channel round the north is the long way when the strait is dry."""
    out = Path(out_dir)
    (out / "assets").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    tint = np.random.default_rng([seed, 1])  # colour noise apart, so the water stays as it was
    crs = CRS.from_epsg(32632)
    (cx,), (cy,) = warp_transform("EPSG:4326", crs, [centre_lonlat[0]], [centre_lonlat[1]])
    res = 10.0
    west, north = round(cx - size * res / 2, -1), round(cy + size * res / 2, -1)
    transform = Affine(res, 0, west, 0, -res, north)
    parts = _layout(size, canal)
    bounds = (west, north - size * res, west + size * res, north)
    wgs_bounds = transform_bounds(crs, "EPSG:4326", *bounds)

    catalog = pystac.Catalog(id="synthetic-lake", description="Synthetic lake scenes for tests")
    n_strait = round(strait_water_fraction * scenes)
    n_bay = round(bay_water_fraction * scenes)
    strait_wet = rng.permutation([True] * n_strait + [False] * (scenes - n_strait))
    bay_wet = rng.permutation([True] * n_bay + [False] * (scenes - n_bay))
    # June of 2019-2022, a few days apart: inside a 30-day seasonal window from 1 June.
    dates = [
        dt.datetime(2019 + i % 4, 6, 1, 10, 30, tzinfo=dt.UTC) + dt.timedelta(days=(i // 4) % 29)
        for i in range(scenes)
    ]
    # What the water carries: a turbid plume where a river comes into the main basin (red
    # water), and an algal bloom in the second basin (red edge over red).
    s = size / 400.0
    rr, cc = np.mgrid[0:size, 0:size].astype(float)
    plume = np.exp(-((rr - INFLOW[0] * s) ** 2 + (cc - INFLOW[1] * s) ** 2) / (45 * s) ** 2)
    bloom = np.exp(-((rr - BLOOM[0] * s) ** 2 + (cc - BLOOM[1] * s) ** 2) / (30 * s) ** 2)
    algae = np.random.default_rng([seed, 2])  # apart again: every other band stays as it was
    for i in range(scenes):
        water = parts["main"] | parts["second"]
        water |= parts["strait"] & strait_wet[i]
        water |= parts["bay"] & bay_wet[i]
        cloud = None
        if i % 4 == 1 or i == scenes - 1:
            cloud = size * 0.45 if i == scenes - 1 else size * 0.08  # the last: mostly cloud
        bands = _scene_bands(water, rng, tint, cloud, (plume, bloom, algae))
        item_id = f"S2X_SYN_{dates[i]:%Y%m%d}_{i}_L2A"
        item, files = _scene_item(out, item_id, dates[i], bands, i % 2 == 0)
        item.geometry, item.bbox = _footprint(wgs_bounds), list(wgs_bounds)
        for key, (path, dn) in files.items():
            coarse = key in ("scl", "swir16", "rededge1")  # 20 m bands
            _write(path, dn, transform @ Affine.scale(2) if coarse else transform, crs)
        catalog.add_item(item)
    catalog.normalize_hrefs(str(out / "catalog"))
    catalog.save(catalog_type=pystac.CatalogType.SELF_CONTAINED)

    def lonlat(row: float, col: float) -> list[float]:
        x, y = transform @ (col + 0.5, row + 0.5)
        (lon,), (lat,) = warp_transform(crs, "EPSG:4326", [x], [y])
        return [round(lon, 7), round(lat, 7)]

    strait_cols = np.flatnonzero(parts["strait"].any(axis=0))
    truth = {
        "bbox": list(wgs_bounds),
        "size": size,
        "grid": {"crs": crs.to_string(), "transform": list(transform)[:6]},
        "scenes": scenes,
        "cloudy_scene_dropped": f"S2X_SYN_{dates[-1]:%Y%m%d}_{scenes - 1}_L2A",
        "strait": {
            "from": lonlat(200 * s, float(strait_cols.min()) - 1),
            "to": lonlat(200 * s, float(strait_cols.max()) + 1),
            "water_fraction": n_strait / scenes,
            # The mostly cloudy last scene is dropped; the strait is clear in all others.
            "p_block": 1 - float(np.mean(strait_wet[:-1])) if scenes > 1 else 1 - n_strait,
        },
        "bay_water_fraction": n_bay / scenes,
        "start": lonlat(300 * s, 140 * s),
        "targets": [lonlat(r * s, c * s) for r, c in (CANAL_TARGETS if canal else TARGETS)],
        "windy": True,
        "canal": canal,
        "turbid_inflow": lonlat(INFLOW[0] * s, INFLOW[1] * s),
        "bloom": lonlat(BLOOM[0] * s, BLOOM[1] * s),
    }
    (out / "truth.json").write_text(json.dumps(truth, indent=1), encoding="utf-8")
    return SyntheticLake(out / "catalog" / "catalog.json", truth)


@dataclass(frozen=True)
class OutlineLake:
    """Scenes rendered from a real lake outline: where the catalogue is, its grid and the
    truth (each island's passage, how often low water closes it)."""

    catalog: Path
    grid: Grid
    truth: dict[str, Any]


def write_outline_lake(
    outline: BaseGeometry,
    out_dir: str | Path,
    *,
    scenes: int = 10,
    resolution_m: float = 20.0,
    bars: int = 2,
    max_low_water_m: float = 50.0,
    seed: int = 0,
) -> OutlineLake:
    """Sentinel-2-like scenes of a real outline (WGS84) as a static STAC catalogue.

    The outline is rasterised on its UTM grid with a 300 m margin. Up to `bars` bars of land
    (80 m wide: a spit, a beaver dam, a causeway) cross the lake, each with one narrow gap
    50-100 m wide and, half the time, a wide way through 1 km or more along it: the long way
    round when the narrow gap is dry. In each scene the water stands lower by a random 0 to
    `max_low_water_m` (the shore recedes that far), so a gap of width w is dry in the scenes
    whose low water exceeds w / 2: the seasonal change that opens and closes narrow
    passages. The truth gives each gap's state in each scene (open, dry, or hidden by a
    cloud). Scenes are dated in June 2018-2022; every fourth carries a small cloud and the
    last is mostly cloud, as a real search returns.
    """
    out = Path(out_dir)
    (out / "assets").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng([seed, 2])
    tint = np.random.default_rng([seed, 3])
    centre = outline.centroid
    crs = utm_crs(centre.x, centre.y)
    local = shape(transform_geom("EPSG:4326", crs, mapping(outline)))
    r = resolution_m
    west, south, east, north = local.buffer(300.0).bounds
    west, south = math.floor(west / r) * r, math.floor(south / r) * r
    east, north = math.ceil(east / r) * r, math.ceil(north / r) * r
    grid = Grid(
        crs, Affine(r, 0, west, 0, -r, north), round((east - west) / r), round((north - south) / r)
    )
    lake = rasterize(
        [local], out_shape=(grid.height, grid.width), transform=grid.transform, dtype=np.uint8
    ).astype(bool)
    land_distance = ndimage.distance_transform_edt(lake) * r  # metres to the shore
    rr, cc = np.mgrid[0 : grid.height, 0 : grid.width].astype(float)
    passages: list[dict[str, Any]] = []
    kept_open = np.zeros_like(lake)  # the gaps of earlier bars: no later bar crosses them
    for _ in range(bars):
        room = np.flatnonzero((land_distance >= 150).ravel() & ~kept_open.ravel())
        if room.size == 0:
            break
        row, col = divmod(int(room[rng.integers(room.size)]), grid.width)
        angle = rng.uniform(0, np.pi)
        along = (rr - row) * np.cos(angle) + (cc - col) * np.sin(angle)  # px, on the bar
        across = -(rr - row) * np.sin(angle) + (cc - col) * np.cos(angle)
        gap = float(rng.uniform(50.0, 100.0))
        gaps = np.abs(along) * r < gap / 2
        wide = None
        if rng.random() < 0.5:  # a second, wide way through, far along the bar
            on_bar = np.flatnonzero((np.abs(across) < 1) & lake & (np.abs(along) * r > 1000))
            if on_bar.size:
                t = along.ravel()[on_bar[rng.integers(on_bar.size)]]
                gaps |= np.abs(along - t) * r < 150.0
                wide = float(t)
        bar = lake & (np.abs(across) * r < 40.0) & ~gaps
        if (bar & kept_open).any():
            continue
        lake &= ~bar
        kept_open |= (np.abs(across) * r < 60.0) & gaps
        land_distance = ndimage.distance_transform_edt(lake) * r
        passage: dict[str, Any] = {"pixel": (row, col), "gap_m": round(gap, 1)}
        if wide is not None:
            passage["wide_way_m"] = 300.0
        passages.append(passage)
    low_water = rng.uniform(0.0, max_low_water_m, scenes)
    for passage in passages:
        row, col = passage.pop("pixel")
        lon, lat = grid.to_lonlat([row], [col])
        passage["gap"] = [round(lon[0], 7), round(lat[0], 7)]
        passage["half_width_m"] = round(float(land_distance[row, col]), 1)
        passage["states"] = ["open" if land_distance[row, col] > w else "dry" for w in low_water]
        passage["pixel"] = (row, col)

    wgs_bounds = grid.wgs84_bounds()
    catalog = pystac.Catalog(id="outline-lake", description="Scenes rendered from an outline")
    epsg = int(crs.to_epsg() or 32632)
    scene_ids = []
    for i in range(scenes):
        date = dt.datetime(2018 + i % 5, 6, 2 + 6 * (i // 5) % 28, 10, 30, tzinfo=dt.UTC)
        cloud = None
        if i % 4 == 1 or i == scenes - 1:
            cloud = min(grid.height, grid.width) * (0.45 if i == scenes - 1 else 0.08)
        bands = _scene_bands(land_distance > low_water[i], rng, tint, cloud)
        for passage in passages:  # a gap under a cloud or its shadow is not seen that day
            if bands["scl"][passage["pixel"]] in (3, 9):
                passage["states"][i] = "hidden"
        item_id = f"S2X_LAKE_{date:%Y%m%d}_{i}_L2A"
        scene_ids.append(item_id)
        item, files = _scene_item(out, item_id, date, bands, i % 2 == 0, epsg)
        item.geometry, item.bbox = _footprint(wgs_bounds), list(wgs_bounds)
        for key, (path, dn) in files.items():
            coarse = key in ("scl", "swir16")
            _write(path, dn, grid.transform @ Affine.scale(2) if coarse else grid.transform, crs)
        catalog.add_item(item)
    catalog.normalize_hrefs(str(out / "catalog"))
    catalog.save(catalog_type=pystac.CatalogType.SELF_CONTAINED)
    for passage in passages:
        del passage["pixel"]
    truth = {
        "bbox": list(wgs_bounds),
        "grid": {"crs": crs.to_string(), "width": grid.width, "height": grid.height},
        "scenes": scene_ids,
        "low_water_m": [round(float(v), 1) for v in low_water],
        "passages": passages,
    }
    (out / "truth.json").write_text(json.dumps(truth, indent=1), encoding="utf-8")
    return OutlineLake(out / "catalog" / "catalog.json", grid, truth)


def _scene_bands(
    water: npt.NDArray[np.bool_],
    rng: np.random.Generator,
    tint: np.random.Generator,
    cloud_radius: float | None,
    quality: tuple[npt.NDArray[Any], npt.NDArray[Any], np.random.Generator] | None = None,
) -> dict[str, Any]:
    """One scene's reflectances (green, nir, swir16 for MNDWI; red and blue for the
    true-colour picture) and its SCL classes, with a cloud and its shadow when `cloud_radius`
    is given. `quality` (a turbid plume and an algal bloom, 0 to 1, and their noise) tints
    the water's red and adds a red-edge band (rededge1) for the water-quality indices."""
    shape = water.shape
    green = np.where(water, 0.07, 0.09) + rng.normal(0, 0.006, shape)
    nir = np.where(water, 0.02, 0.28) + rng.normal(0, 0.012, shape)
    # Dark blue-green water, vegetated shores: only for the true-colour picture.
    red = np.where(water, 0.03, 0.06) + tint.normal(0, 0.004, shape)
    rededge = None
    if quality is not None:
        plume, bloom, algae = quality
        red = red + np.where(water, 0.025 * plume, 0.0)
        rededge = np.where(water, red + 0.002 + 0.03 * bloom, 0.15) + algae.normal(0, 0.003, shape)
    blue = np.where(water, 0.06, 0.04) + tint.normal(0, 0.004, shape)
    # SWIR B11: black over water, bright over vegetation; drawn from `tint` too, so adding it
    # left every scene's green and NIR as they were.
    swir = np.where(water, 0.01, 0.2) + tint.normal(0, 0.01, shape)
    scl = np.where(water, 6, 4).astype(np.uint8)
    if cloud_radius is not None:
        # A cloud in the north-west quarter (away from the demo lake's strait), its shadow
        # beside it.
        rr, cc = np.mgrid[0 : shape[0], 0 : shape[1]]
        r0, c0 = rng.uniform(60, 120) * shape[0] / 400, rng.uniform(60, 160) * shape[1] / 400
        radius = cloud_radius
        cloud = (rr - r0) ** 2 + (cc - c0) ** 2 <= radius**2
        shadow = (
            (rr - r0 - radius * 0.6) ** 2 + (cc - c0 - radius * 0.6) ** 2 <= (radius * 0.8) ** 2
        ) & ~cloud
        green = np.where(cloud, 0.45, np.where(shadow, green * 0.4, green))
        nir = np.where(cloud, 0.48, np.where(shadow, nir * 0.4, nir))
        red = np.where(cloud, 0.44, np.where(shadow, red * 0.4, red))
        blue = np.where(cloud, 0.47, np.where(shadow, blue * 0.4, blue))
        swir = np.where(cloud, 0.35, np.where(shadow, swir * 0.4, swir))
        if rededge is not None:
            rededge = np.where(cloud, 0.46, np.where(shadow, rededge * 0.4, rededge))
        scl = np.where(cloud, 9, np.where(shadow, 3, scl)).astype(np.uint8)
    bands = {"green": green, "nir": nir, "red": red, "blue": blue, "swir16": swir, "scl": scl}
    if rededge is not None:
        bands["rededge1"] = rededge
    return bands


def _scene_item(
    out: Path,
    item_id: str,
    date: dt.datetime,
    bands: dict[str, Any],
    new_baseline: bool,
    epsg: int = 32632,
) -> tuple[pystac.Item, dict[str, tuple[Path, npt.NDArray[Any]]]]:
    """The scene's STAC item with one asset per band, and each asset's file with what it is to
    hold: digital numbers under the processing baseline's offset, SWIR (the mean of each 2 x 2
    block) and SCL at 20 m like the real product."""
    offset = 0.1 if new_baseline else 0.0
    dn = {
        key: np.clip(np.round((bands[key] + offset) / SCALE), 1, 65535).astype(np.uint16)
        for key in ("green", "nir", "red", "blue")
    }
    for key in ("swir16", "rededge1"):
        if key not in bands:
            continue
        fine = bands[key]
        h, w = fine.shape[0] // 2 * 2, fine.shape[1] // 2 * 2
        coarse = fine[:h, :w].reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3))
        dn[key] = np.clip(np.round((coarse + offset) / SCALE), 1, 65535).astype(np.uint16)
    dn["scl"] = bands["scl"][::2, ::2]
    cloud_cover = float(np.isin(bands["scl"], [8, 9, 10]).mean() * 100)
    item = pystac.Item(
        id=item_id,
        geometry=None,
        bbox=None,
        datetime=date,
        properties={
            "eo:cloud_cover": round(cloud_cover, 2),
            "s2:processing_baseline": "05.00" if new_baseline else "03.00",
            "proj:epsg": epsg,
        },
        collection="sentinel-2-l2a",
    )
    files = {key: (out / "assets" / f"{item_id}_{key}.tif", dn[key]) for key in dn}
    for key, (path, _) in files.items():
        raster: list[dict[str, Any]] = [
            {"nodata": 0, "data_type": "uint8" if key == "scl" else "uint16"}
        ]
        if key != "scl":
            # Old-baseline items wrongly state the new offset, as real items sometimes do.
            raster[0].update({"scale": SCALE, "offset": -0.1})
        item.add_asset(
            key,
            pystac.Asset(
                href=str(path.resolve()),
                media_type=pystac.MediaType.COG,
                roles=["data"],
                extra_fields={"raster:bands": raster},
            ),
        )
    return item, files


def _footprint(bounds: tuple[float, float, float, float]) -> dict[str, Any]:
    west, south, east, north = bounds
    ring = [[west, south], [east, south], [east, north], [west, north], [west, south]]
    return {"type": "Polygon", "coordinates": [ring]}


def _write(path: Path, data: npt.NDArray[Any], transform: Affine, crs: CRS) -> None:
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=data.shape[1],
        height=data.shape[0],
        count=1,
        dtype=data.dtype,
        crs=crs,
        transform=transform,
        nodata=0,
        tiled=True,
        blockxsize=256,
        blockysize=256,
        compress="deflate",
    ) as dst:
        dst.write(data, 1)
