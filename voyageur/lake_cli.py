"""`voyageur water`, `voyageur graph` and `voyageur lake`: from satellite scenes to a lake graph."""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path
from typing import Annotated, Any

import typer

from shared.errors import VoyageurError
from voyageur.groups import command_group

__all__ = ["graph_app", "lake_app", "water_app"]

water_app = command_group("Water probability from Sentinel-2 scenes.")
graph_app = command_group("Stochastic lake graphs from water probability.")
lake_app = command_group("Whole areas: fetch scenes, mask water, build the graph.")


def _print(payload: Any) -> None:
    typer.echo(json.dumps(payload, default=str))


def parse_lonlat(text: str, what: str) -> tuple[float, float]:
    """'LON,LAT' in degrees."""
    try:
        lon, lat = (float(v) for v in text.split(","))
    except ValueError:
        raise VoyageurError(
            f"{what} {text!r}: expected LON,LAT in degrees, e.g. 7.05,46.2"
        ) from None
    if not (-180 <= lon <= 180 and -90 <= lat <= 90):
        raise VoyageurError(f"{what} {text!r}: longitude or latitude out of range")
    return lon, lat


def _years(text: str) -> list[int]:
    try:
        if "-" in text:
            a, b = (int(v) for v in text.split("-"))
            return list(range(a, b + 1))
        return [int(v) for v in text.split(",")]
    except ValueError:
        raise VoyageurError(f"--years {text!r}: expected 2018-2022 or 2019,2021") from None


def _month_day(text: str) -> tuple[int, int]:
    try:
        month, day = (int(v) for v in text.split("-"))
        dt.date(2000, month, day)
    except ValueError:
        raise VoyageurError(f"--from {text!r}: expected MM-DD, e.g. 06-01") from None
    return month, day


def _aoi(bbox: str | None, aoi: Path | None) -> Any:
    if (bbox is None) == (aoi is None):
        raise VoyageurError("give the area as --bbox W,S,E,N or --aoi FILE.geojson (one of them)")
    if bbox is not None:
        try:
            return [float(v) for v in bbox.split(",")]
        except ValueError:
            raise VoyageurError(f"--bbox {bbox!r}: expected four numbers W,S,E,N") from None
    assert aoi is not None
    try:
        data = json.loads(aoi.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise VoyageurError(f"{aoi}: cannot read a GeoJSON area ({exc})") from None
    if data.get("type") == "FeatureCollection":
        data = data["features"][0]
    return data


@water_app.command("mask")
def water_mask_command(
    scenes: Annotated[list[Path], typer.Argument(help="Multi-band scene GeoTIFFs.")],
    green_band: Annotated[int, typer.Option(help="1-based band number of green (B03).")],
    nir_band: Annotated[int, typer.Option(help="1-based band number of near infrared (B08).")],
    out: Annotated[Path, typer.Option(help="Water-probability GeoTIFF to write.")],
    valid_band: Annotated[
        int | None, typer.Option(help="Band that is 0 where a pixel is masked (optional).")
    ] = None,
) -> None:
    """NDWI and a per-scene mixture, averaged: float32 water probability on the first grid."""
    from server.pipeline import mask_files

    _print(mask_files(list(scenes), green_band, nir_band, out, valid_band=valid_band))


@graph_app.command("build")
def graph_build_command(
    water: Annotated[Path, typer.Option(help="Water-probability GeoTIFF.")],
    start: Annotated[str, typer.Option(help="LON,LAT of the start and end of the mission.")],
    target: Annotated[list[str], typer.Option(help="LON,LAT of a sampling site; repeat.")],
    out_dir: Annotated[
        Path, typer.Option(help="Where instance.json, graph.geojson and graph.png go.")
    ],
    windy_p: Annotated[
        float, typer.Option(help="Blocking probability of windy edges (0 disables them).")
    ] = 0.1,
    deterministic: Annotated[float, typer.Option(help="Sure-water threshold.")] = 0.9,
    stochastic: Annotated[float, typer.Option(help="Uncertain-water threshold.")] = 0.5,
) -> None:
    """Build the stochastic lake graph (PCCTP instance) for a start and targets."""
    from server.pipeline import build_lake_graph

    summary = build_lake_graph(
        water,
        parse_lonlat(start, "--start"),
        [parse_lonlat(t, "--target") for t in target],
        out_dir,
        {
            "windy_p_block": windy_p,
            "deterministic_threshold": deterministic,
            "stochastic_threshold": stochastic,
        },
    )
    _print(summary)


@lake_app.command("synthetic")
def lake_synthetic_command(
    out_dir: Annotated[Path, typer.Option(help="Where the catalogue and truth.json go.")],
    size: Annotated[int, typer.Option(min=100, max=4000, help="Pixels per side (10 m).")] = 400,
    scenes: Annotated[int, typer.Option(min=1, max=200)] = 12,
    seed: int = 0,
) -> None:
    """Write a synthetic lake: Sentinel-2-like GeoTIFF scenes in a static STAC catalogue."""
    from server.imagery.synthetic import write_synthetic_lake

    lake = write_synthetic_lake(out_dir, size=size, scenes=scenes, seed=seed)
    _print({"catalog": str(lake.catalog), "truth": lake.truth})


def _fetch(
    bbox: str | None,
    aoi: Path | None,
    years: str,
    start_day: str,
    days: int,
    max_cloud: float,
    catalog: Path | None,
    stac_url: str | None,
    out_dir: Path,
    min_valid: float,
) -> dict[str, Any]:
    from server.imagery.stac import SceneQuery, seasonal_windows
    from server.pipeline import fetch_water

    month, day = _month_day(start_day)
    query = SceneQuery(
        aoi=_aoi(bbox, aoi),
        windows=seasonal_windows(_years(years), month, day, days),
        max_cloud_cover=max_cloud,
    )
    from voyageur.cli import progress_bar

    with progress_bar() as bar:
        task = bar.add_task("fetching", total=1.0)
        return fetch_water(
            query,
            out_dir,
            catalog=catalog,
            stac_url=stac_url,
            min_valid_fraction=min_valid,
            progress=lambda f, m: bar.update(task, completed=f, description=m),
        )


FetchBbox = Annotated[str | None, typer.Option(help="Area as W,S,E,N degrees.")]
FetchAoi = Annotated[Path | None, typer.Option(help="Area as a GeoJSON polygon file.")]
FetchYears = Annotated[str, typer.Option(help="Years, 2018-2022 or 2019,2021.")]
FetchFrom = Annotated[str, typer.Option("--from", help="Window start in each year, MM-DD.")]
FetchDays = Annotated[int, typer.Option(min=1, max=366, help="Window length in days.")]
FetchCloud = Annotated[float, typer.Option(min=0, max=100, help="eo:cloud_cover below this.")]
FetchCatalog = Annotated[
    Path | None, typer.Option(help="A local static STAC catalogue instead of the API.")
]
FetchUrl = Annotated[str | None, typer.Option(help="STAC API URL (default Earth Search v1).")]
FetchValid = Annotated[
    float, typer.Option(min=0, max=1, help="Drop scenes with less clear area than this.")
]


@lake_app.command("fetch")
def lake_fetch_command(
    out_dir: Annotated[
        Path, typer.Option(help="Scenes cache, water_probability.tif, scenes.json.")
    ],
    bbox: FetchBbox = None,
    aoi: FetchAoi = None,
    years: FetchYears = "2018-2022",
    start_day: FetchFrom = "06-01",
    days: FetchDays = 30,
    max_cloud: FetchCloud = 30.0,
    catalog: FetchCatalog = None,
    stac_url: FetchUrl = None,
    min_valid: FetchValid = 0.5,
) -> None:
    """Search Sentinel-2 L2A, read the area from each scene, and average water masks."""
    _print(
        _fetch(bbox, aoi, years, start_day, days, max_cloud, catalog, stac_url, out_dir, min_valid)
    )


@lake_app.command("build")
def lake_build_command(
    out_dir: Annotated[Path, typer.Option(help="Where every step writes.")],
    start: Annotated[str, typer.Option(help="LON,LAT of the start and end.")],
    target: Annotated[list[str], typer.Option(help="LON,LAT of a sampling site; repeat.")],
    bbox: FetchBbox = None,
    aoi: FetchAoi = None,
    years: FetchYears = "2018-2022",
    start_day: FetchFrom = "06-01",
    days: FetchDays = 30,
    max_cloud: FetchCloud = 30.0,
    catalog: FetchCatalog = None,
    stac_url: FetchUrl = None,
    min_valid: FetchValid = 0.5,
    windy_p: Annotated[float, typer.Option(help="Blocking probability of windy edges.")] = 0.1,
) -> None:
    """Fetch -> mask -> graph for an area, in one go."""
    from server.pipeline import build_lake_graph

    fetched = _fetch(
        bbox, aoi, years, start_day, days, max_cloud, catalog, stac_url, out_dir, min_valid
    )
    graph = build_lake_graph(
        out_dir / "water_probability.tif",
        parse_lonlat(start, "--start"),
        [parse_lonlat(t, "--target") for t in target],
        out_dir,
        {"windy_p_block": windy_p},
    )
    _print({"scenes_used": fetched["scenes_used"], "dropped": len(fetched["dropped"]), **graph})


@lake_app.command("bench")
def lake_bench_command(
    size: Annotated[int, typer.Option(min=100, help="Pixels per side (10 m).")] = 1000,
    scenes: Annotated[int, typer.Option(min=1)] = 40,
    nodes: Annotated[int, typer.Option(min=2, help="Nodes for the all-pairs timing.")] = 30,
    repeats: Annotated[int, typer.Option(min=1)] = 3,
    work_dir: Annotated[Path | None, typer.Option(help="Keep the synthetic lake here.")] = None,
) -> None:
    """Time mask + graph on a synthetic area, and all-pairs paths between many nodes."""
    import statistics
    import tempfile
    import time

    import numpy as np

    from server.graph.build import build_graph
    from server.imagery.grid import Grid
    from server.imagery.rasters import read_probability
    from server.imagery.stac import SceneQuery, seasonal_windows
    from server.imagery.synthetic import write_synthetic_lake
    from server.pipeline import fetch_water
    from voyageur.cli import err

    root = Path(work_dir) if work_dir else Path(tempfile.mkdtemp(prefix="voyageur-bench-"))
    err.print(f"writing a {size} x {size} px lake with {scenes} scenes under {root}")
    lake = write_synthetic_lake(root / "lake", size=size, scenes=scenes)
    truth = lake.truth
    query = SceneQuery(
        aoi=truth["bbox"], windows=seasonal_windows(range(2019, 2023), days=60), max_cloud_cover=90
    )
    mask_s, graph_s, pairs_s = [], [], []
    for r in range(repeats):
        out = root / f"run{r}"
        began = time.perf_counter()
        fetched = fetch_water(query, out, catalog=lake.catalog)
        mask_s.append(time.perf_counter() - began)
        prob, grid = read_probability(out / "water_probability.tif")
        began = time.perf_counter()
        build_graph(prob, grid, tuple(truth["start"]), [tuple(t) for t in truth["targets"]])
        graph_s.append(time.perf_counter() - began)
        # All-pairs: start plus nodes-1 targets spread over sure water.
        sure = np.argwhere(np.nan_to_num(prob) > 0.95)
        rng = np.random.default_rng(r)
        picks = sure[rng.choice(len(sure), size=nodes, replace=False)]
        lons, lats = Grid.to_lonlat(grid, picks[:, 0].tolist(), picks[:, 1].tolist())
        points = list(zip(lons, lats, strict=True))
        began = time.perf_counter()
        graph = build_graph(
            prob, grid, points[0], points[1:], {"windy_p_block": 0, "snap_radius_m": 50}
        )
        pairs_s.append(time.perf_counter() - began)
        err.print(
            f"run {r + 1}: fetch+mask {mask_s[-1]:.1f} s ({fetched['scenes_used']} scenes),"
            f" graph {graph_s[-1]:.1f} s, {len(graph.nodes)}-node all-pairs "
            f"{pairs_s[-1]:.1f} s"
        )

    def spread(values: list[float]) -> dict[str, float]:
        return {
            "median": round(statistics.median(values), 3),
            "min": round(min(values), 3),
            "max": round(max(values), 3),
        }

    _print(
        {
            "size_px": size,
            "scenes": scenes,
            "repeats": repeats,
            "fetch_and_mask_s": spread(mask_s),
            "graph_s": spread(graph_s),
            "mask_plus_graph_s": spread([a + b for a, b in zip(mask_s, graph_s, strict=True)]),
            "all_pairs_s": spread(pairs_s),
            "nodes": nodes,
        }
    )
