"""One lake of a study, start to end: scenes, water probability, target sets, graphs, every
method evaluated exactly. A pure task (files in its own folder, a result out): it runs in a
local process or on a Dask worker alike."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from server.errors import GraphError, ImageryError, RasterError
from server.imagery.grid import Grid
from server.imagery.rasters import read_probability
from server.imagery.stac import SceneQuery, seasonal_windows
from server.lake_studies.outlines import Lake
from server.lake_studies.spec import LakeStudySpec
from server.pipeline import build_lake_graph, fetch_water
from shared.errors import InstanceError
from shared.planning.evaluate import METHODS, compare
from shared.planning.instance import Instance

__all__ = ["SamplingError", "lake_folder", "sample_targets", "study_lake"]

SHORE_BAND_M = (30.0, 120.0)
"""How far from the edge of sure water the start lies: near the shore, as a boat is launched."""


class SamplingError(GraphError):
    """A target set does not fit on the lake's sure water."""


def lake_folder(folder: Path, lake: Lake) -> Path:
    return folder / f"lake-{lake.index:04d}"


def _fetch(lake: Lake, spec: LakeStudySpec, out: Path) -> dict[str, Any]:
    imagery = spec.imagery
    if imagery.source == "synthetic":
        from server.imagery.synthetic import write_outline_lake

        rendered = write_outline_lake(
            lake.outline,
            out / "render",
            scenes=imagery.scenes,
            resolution_m=imagery.resolution_m,
            seed=spec.seed * 100_003 + lake.index,
        )
        area: Any = list(rendered.grid.wgs84_bounds())
        catalog: Path | None = rendered.catalog
    else:
        area, catalog = list(lake.outline.buffer(0.003).bounds), None
    query = SceneQuery(
        aoi=area,
        windows=seasonal_windows(imagery.years, imagery.month, imagery.day, imagery.days),
        max_cloud_cover=imagery.max_cloud_cover,
    )
    kwargs: dict[str, Any] = {"catalog": catalog} if catalog else {"stac_url": imagery.stac_url}
    fetched = fetch_water(
        query,
        out,
        min_valid_fraction=imagery.min_valid_fraction,
        resolution_m=imagery.resolution_m,
        figures=False,
        **kwargs,
    )
    truth = out / "render" / "truth.json"
    if truth.exists():
        fetched["truth"] = json.loads(truth.read_text(encoding="utf-8"))
    # The scenes are re-rendered or re-fetched at will; the water probability is what stays.
    shutil.rmtree(out / "render", ignore_errors=True)
    shutil.rmtree(out / "scenes", ignore_errors=True)
    return fetched


def sure_water(probability: npt.NDArray[np.float32], threshold: float) -> npt.NDArray[np.bool_]:
    """The largest connected body of sure water: where every target set of the lake lies."""
    sure = np.nan_to_num(probability, nan=0.0) >= threshold
    labels, count = ndimage.label(sure)
    if count == 0:
        return sure
    sizes = np.bincount(labels.ravel())[1:]
    return np.asarray(labels == 1 + int(np.argmax(sizes)))


def sample_targets(
    sure: npt.NDArray[np.bool_],
    grid: Grid,
    count: int,
    rng: np.random.Generator,
    min_spacing_m: float,
) -> tuple[tuple[float, float], list[tuple[float, float]]]:
    """A start on sure water near the shore and `count` targets on sure water, all at least
    `min_spacing_m` apart, as (lon, lat)."""
    res = grid.resolution_m
    inland = ndimage.distance_transform_edt(sure) * res
    shore = np.flatnonzero(((inland >= SHORE_BAND_M[0]) & (inland <= SHORE_BAND_M[1])).ravel())
    if shore.size == 0:
        shore = np.flatnonzero((inland >= res).ravel())
    if shore.size == 0:
        raise SamplingError("no sure water wide enough for a start (every scene's water)")
    open_water = np.flatnonzero((inland >= res).ravel())
    chosen = [int(shore[rng.integers(shore.size)])]
    spacing_px = min_spacing_m / res
    for _ in range(60 * count):
        if len(chosen) == count + 1:
            break
        candidate = int(open_water[rng.integers(open_water.size)])
        rows, cols = np.divmod(np.array([*chosen, candidate]), grid.width)
        if np.hypot(rows[:-1] - rows[-1], cols[:-1] - cols[-1]).min() >= spacing_px:
            chosen.append(candidate)
    if len(chosen) < count + 1:
        raise SamplingError(
            f"only {len(chosen) - 1} of {count} targets fit on the sure water "
            f"{min_spacing_m:g} m apart; lower min_spacing_m or max_targets"
        )
    rows, cols = np.divmod(np.array(chosen), grid.width)
    lons, lats = grid.to_lonlat(rows.tolist(), cols.tolist())
    points = [(round(lon, 7), round(lat, 7)) for lon, lat in zip(lons, lats, strict=True)]
    return points[0], points[1:]


def _solve_set(
    out: Path,
    spec: LakeStudySpec,
    start: tuple[float, float],
    targets: list[tuple[float, float]],
) -> dict[str, Any]:
    """Build the set's graph and evaluate every method on it: the set's row and what the
    server stores (the instance, the graph's GeoJSON, PCCTP's policy)."""
    began = time.perf_counter()
    built = build_lake_graph(
        out.parent / "water_probability.tif",
        start,
        targets,
        out,
        spec.graph,
        figure=False,
        cache_dir=out.parent / "graph-cache",
    )
    graph_seconds = time.perf_counter() - began
    document = json.loads((out / "instance.json").read_text(encoding="utf-8"))
    comparison = compare(Instance.parse(document), time_limit_s=spec.time_limit_s)
    privileged = comparison.privileged_expected_cost
    row: dict[str, Any] = {
        "status": "ok",
        "solver_status": comparison.status.value,
        "nodes": built["nodes"],
        "edges": built["edges"],
        "pinch_edges": built["pinch_edges"],
        "windy_edges": built["windy_edges"],
        "graph_seconds": round(graph_seconds, 3),
        "privileged_cost_m": round(privileged, 2),
    }
    for method in METHODS:
        r = comparison.methods[method]
        row[f"{method}_cost_m"] = round(r.expected_cost, 2)
        row[f"{method}_regret_m"] = round(r.expected_regret, 2)
        row[f"{method}_relative_regret"] = round(r.relative_regret, 6)
        row[f"{method}_seconds"] = round(r.seconds, 4)
    solved = comparison.solved
    assert solved.statistics is not None
    stored = {
        "document": document,
        "geojson": json.loads((out / "graph.geojson").read_text(encoding="utf-8")),
        "policy": solved.policy,
        "lower_bound": solved.lower_bound,
        "statistics": {**solved.summary(), **solved.statistics.as_dict()},
    }
    return {**row, "stored": stored}


def study_lake(lake: Lake, spec: LakeStudySpec, folder: Path) -> dict[str, Any]:
    """The whole pipeline on one lake. A lake that cannot be studied (no valid scene, no sure
    water) comes back `failed` with its reason; so does each target set that cannot."""
    began = time.perf_counter()
    out = lake_folder(folder, lake)
    out.mkdir(parents=True, exist_ok=True)
    result: dict[str, Any] = {
        "index": lake.index,
        "name": lake.name,
        "outline": lake.geojson,
        "bbox": list(lake.outline.bounds),
        "folder": str(out),
        "sets": [],
    }
    try:
        fetched = _fetch(lake, spec, out)
        probability, grid = read_probability(out / "water_probability.tif")
    except (ImageryError, RasterError) as exc:
        return {**result, "status": "failed", "reason": str(exc), "seconds": _since(began)}
    result["scenes_used"] = fetched["scenes_used"]
    result["water_bounds"] = fetched["overlays"]["water"]["bounds"]  # of the map's overlay
    if "truth" in fetched:
        result["passages"] = fetched["truth"]["passages"]
    threshold = spec.graph.deterministic_threshold
    sure = sure_water(probability, threshold)
    if not sure.any():
        reason = f"no sure water: no pixel is water in {threshold:.0%} of the scenes"
        return {**result, "status": "failed", "reason": reason, "seconds": _since(began)}
    result["sure_water_km2"] = round(float(sure.sum()) * grid.resolution_m**2 / 1e6, 3)
    for k, count in enumerate(spec.target_counts()):
        entry: dict[str, Any] = {"set": k, "targets": count}
        try:
            rng = np.random.default_rng([spec.seed, lake.index, k])
            start, targets = sample_targets(sure, grid, count, rng, spec.min_spacing_m)
            entry.update(_solve_set(out / f"set-{k}", spec, start, targets))
        except (GraphError, InstanceError, RuntimeError) as exc:
            entry.update(status="failed", reason=str(exc))
        result["sets"].append(entry)
    ok = [s for s in result["sets"] if s["status"] == "ok"]
    result["status"] = "done" if ok else "failed"
    if not ok:
        result["reason"] = "no target set could be solved: " + "; ".join(
            s["reason"] for s in result["sets"]
        )
    result["seconds"] = _since(began)
    return result


def _since(began: float) -> float:
    return round(time.perf_counter() - began, 3)
