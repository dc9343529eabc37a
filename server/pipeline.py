"""The imagery -> water -> graph pipeline as steps that write their results to a folder.

Each step is what a job will run: inputs in, files and a small summary out, progress reported
through a callback.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from server.errors import ImageryError, RasterError
from server.graph.build import GraphParameters, build_graph
from server.graph.cache import PathCache
from server.imagery.grid import Grid
from server.imagery.rasters import read_bands, read_probability, write_probability
from server.imagery.scenes import SceneCache, read_scenes
from server.imagery.stac import SceneQuery, search_api, search_catalog
from server.water import WaterMask, iou, ndwi, scene_water, water_probability
from server.water.quality import seasonal_indices, write_quality

__all__ = ["build_lake_graph", "fetch_water", "mask_files"]

Progress = Callable[[float, str], None]


def _quiet(fraction: float, message: str) -> None:
    return None


def _write_json(path: Path, payload: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(payload, indent=1, default=str) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def fetch_water(
    query: SceneQuery,
    out_dir: str | Path,
    *,
    catalog: str | Path | None = None,
    stac_url: str | None = None,
    min_valid_fraction: float = 0.5,
    resolution_m: float = 10.0,
    figures: bool = True,
    progress: Progress = _quiet,
) -> dict[str, Any]:
    """Search, read (cached), mask and average: writes water_probability.tif, scenes.json and
    the map overlays (water.png, truecolour.png, overlays.json); with `figures`, also
    water_probability.png. A lake study reads its synthetic scenes at their own 20 m."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    began = time.perf_counter()
    progress(0.0, "searching scenes")
    if catalog is not None:
        items = search_catalog(query, catalog)
    else:
        items = search_api(query, stac_url) if stac_url else search_api(query)
    if not items:
        raise ImageryError(
            f"no scenes under {query.max_cloud_cover:g}% cloud in the windows searched; widen "
            "the windows, add years or raise --max-cloud"
        )
    grid = Grid.for_area(query.aoi, resolution_m)
    cache = SceneCache(out / "scenes")
    done = [0]

    def step(item_id: str) -> None:
        done[0] += 1
        progress(0.1 + 0.8 * done[0] / len(items), f"read {item_id}")

    scenes, dropped = read_scenes(
        items, grid, cache, min_valid_fraction=min_valid_fraction, progress=step
    )
    if not scenes:
        raise ImageryError(
            f"all {len(items)} scenes are mostly cloud or no-data over the area; add years or "
            "lower --min-valid"
        )
    masks = [scene_water(s.green, s.nir, s.valid, swir=s.swir) for s in scenes]
    probability, count = water_probability(masks)
    write_probability(out / "water_probability.tif", probability, grid, count)
    indices = seasonal_indices(scenes, [m.water for m in masks])
    write_quality(out, grid, indices)
    if figures:
        from server.graph.figure import plot_probability  # Matplotlib: not for a plan's graph

        plot_probability(
            probability,
            out / "water_probability.png",
            f"water probability from {len(scenes)} scenes",
            grid.resolution_m,
        )
    progress(0.95, "drawing the map overlays")
    from server.imagery.overlay import write_overlays  # Matplotlib's colour maps

    overlays = write_overlays(out, probability, grid, scenes, indices)
    summary = {
        "scenes_found": len(items),
        "scenes_used": len(scenes),
        "dropped": dropped,
        "scenes": [
            {
                **s.provenance,
                "threshold": round(m.threshold, 4),
                "method": m.method,
                **(
                    {"mndwi_threshold": round(m.mndwi_threshold, 4)}
                    if m.mndwi_threshold is not None
                    else {}
                ),
                **_agreement(m, s.green, s.nir, s.scl_water),
                "valid_fraction": round(s.valid_fraction, 4),
            }
            for s, m in zip(scenes, masks, strict=True)
        ],
        "grid": {"crs": grid.crs.to_string(), "width": grid.width, "height": grid.height},
        "bounds": list(grid.wgs84_bounds()),
        "overlays": overlays,
        "seconds": round(time.perf_counter() - began, 3),
    }
    _write_json(out / "scenes.json", summary)
    progress(1.0, f"water probability from {len(scenes)} scenes")
    return summary


def _agreement(mask: WaterMask, green: Any, nir: Any, scl_water: Any | None) -> dict[str, float]:
    """How a scene's mask agrees with NDWI > 0 and with SCL's water class (water IoU over
    the valid pixels): a check for whoever reads `scenes.json`, not a truth."""
    scores = {"iou_ndwi_gt_0": round(iou(mask.water, ndwi(green, nir) > 0, mask.valid), 4)}
    if scl_water is not None:
        scores["iou_scl_water"] = round(iou(mask.water, scl_water, mask.valid), 4)
    return scores


def mask_files(
    scenes: list[str | Path],
    green_band: int,
    nir_band: int,
    out: str | Path,
    *,
    swir_band: int | None = None,
    valid_band: int | None = None,
) -> dict[str, Any]:
    """`voyageur lake mask`: multi-band scene files to one water-probability GeoTIFF (with
    `swir_band`, the joint NDWI and MNDWI mask of `server.water.scene_water`)."""
    if not scenes:
        raise RasterError("no scene files given")
    masks = []
    grid0: Grid | None = None
    for path in scenes:
        wanted = {"green": green_band, "nir": nir_band}
        if swir_band is not None:
            wanted["swir"] = swir_band
        if valid_band is not None:
            wanted["valid"] = valid_band
        bands, valid, grid = read_bands(path, wanted)
        if grid0 is None:
            grid0 = grid
        elif (grid.crs, tuple(grid.transform), grid.width, grid.height) != (
            grid0.crs,
            tuple(grid0.transform),
            grid0.width,
            grid0.height,
        ):
            raise RasterError(
                f"{path} is on a different grid ({grid.width}x{grid.height}, "
                f"{grid.crs.to_string()}) from {scenes[0]} ({grid0.width}x{grid0.height}, "
                f"{grid0.crs.to_string()}); warp it onto the first scene's grid first"
            )
        if "valid" in bands:
            valid &= bands["valid"] > 0
        if not valid.any():
            raise RasterError(f"{path}: no valid pixels (all no-data or masked)")
        masks.append(scene_water(bands["green"], bands["nir"], valid, swir=bands.get("swir")))
    assert grid0 is not None
    probability, count = water_probability(masks)
    written = write_probability(out, probability, grid0, count)
    return {
        "out": str(written),
        "scenes": len(masks),
        "water_fraction": float(np.nanmean(probability)),
        "thresholds": [round(m.threshold, 4) for m in masks],
        **(
            {"mndwi_thresholds": [round(m.mndwi_threshold or 0.0, 4) for m in masks]}
            if swir_band is not None
            else {}
        ),
        "methods": [m.method for m in masks],
        "water_pixels": [int(np.count_nonzero(m.water)) for m in masks],
    }


def build_lake_graph(
    water: str | Path,
    start: tuple[float, float],
    targets: list[tuple[float, float]],
    out_dir: str | Path,
    parameters: GraphParameters | dict[str, Any] | None = None,
    *,
    figure: bool = True,
    cache_dir: str | Path | None = None,
) -> dict[str, Any]:
    """`voyageur lake graph`: instance.json, graph.geojson and (with `figure`) graph.png in
    `out_dir`. The server's jobs leave the figure out (the web map draws the graph itself,
    and the figure cost a planning click 0.6 s) and keep the paths they find in `cache_dir`
    for the next plan on the same raster (`server.graph.cache`)."""
    probability, grid = read_probability(water)
    began = time.perf_counter()
    params = GraphParameters.model_validate(parameters or {})
    cache = None
    if cache_dir is not None:
        cache = PathCache.open(cache_dir, probability, params.model_dump_json())
    graph = build_graph(probability, grid, start, targets, params, cache)
    if cache is not None:
        cache.save()
    seconds = time.perf_counter() - began
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    instance = graph.instance()
    _write_json(out / "instance.json", instance)
    _write_json(out / "graph.geojson", graph.geojson())
    names = ["instance.json", "graph.geojson"]
    if figure:
        from server.graph.figure import plot_graph

        plot_graph(graph, probability, out / "graph.png")
        names.append("graph.png")
    kinds = [e.kind for e in graph.edges]
    return {
        "nodes": len(graph.nodes),
        "edges": len(graph.edges),
        "pinch_edges": kinds.count("pinch"),
        "windy_edges": kinds.count("windy"),
        "pinch_candidates": graph.pinch_candidates,
        "notes": graph.notes,
        "seconds": round(seconds, 3),
        **(
            {"paths_reused": cache.reused, "paths_searched": cache.searched}
            if cache is not None
            else {}
        ),
        "files": [str(out / n) for n in names],
    }
