"""`voyageur lake`: from satellite scenes to a lake graph, in steps or at once."""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path
from typing import Annotated, Any

import typer

from shared.errors import VoyageurError
from shared.inputs import parse_lonlat
from voyageur.console import command_group, print_json, progress_bar

__all__ = ["app"]

app = command_group(
    "From satellite scenes to a lake graph: synthetic areas, fetch, water mask, graph.\n\n"
    "`build` runs `fetch` and `graph` at once; `mask` makes a water probability from scenes "
    "you already have."
)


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


@app.command("mask")
def water_mask_command(
    scenes: Annotated[list[Path], typer.Argument(help="Multi-band scene GeoTIFFs.")],
    green_band: Annotated[int, typer.Option(help="1-based band number of green (B03).")],
    nir_band: Annotated[int, typer.Option(help="1-based band number of near infrared (B08).")],
    out: Annotated[Path, typer.Option(help="Water-probability GeoTIFF to write.")],
    swir_band: Annotated[
        int | None,
        typer.Option(help="1-based band number of shortwave infrared (B11), for MNDWI."),
    ] = None,
    valid_band: Annotated[
        int | None, typer.Option(help="Band that is 0 where a pixel is masked (optional).")
    ] = None,
) -> None:
    """Per-scene water masks, averaged: float32 water probability on the first grid.

    NDWI's mixture; with --swir-band, joined by MNDWI's where it touches NDWI's water."""
    from server.pipeline import mask_files

    print_json(
        mask_files(
            list(scenes), green_band, nir_band, out, swir_band=swir_band, valid_band=valid_band
        )
    )


@app.command("graph")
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
    print_json(summary)


@app.command("synthetic")
def lake_synthetic_command(
    out_dir: Annotated[Path, typer.Option(help="Where the catalogue and truth.json go.")],
    size: Annotated[int, typer.Option(min=100, max=4000, help="Pixels per side (10 m).")] = 400,
    scenes: Annotated[int, typer.Option(min=1, max=200)] = 12,
    seed: int = 0,
    canal: Annotated[
        bool,
        typer.Option(
            help="A sure canal round the north: the demo's lake, the long way when "
            "the strait is dry (its truth.json then holds the demo's four targets)."
        ),
    ] = False,
) -> None:
    """Write a synthetic lake: Sentinel-2-like GeoTIFF scenes in a static STAC catalogue."""
    from server.imagery.synthetic import write_synthetic_lake

    lake = write_synthetic_lake(out_dir, size=size, scenes=scenes, seed=seed, canal=canal)
    print_json({"catalog": str(lake.catalog), "truth": lake.truth})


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


@app.command("fetch")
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
    print_json(
        _fetch(bbox, aoi, years, start_day, days, max_cloud, catalog, stac_url, out_dir, min_valid)
    )


@app.command("build")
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
    print_json({"scenes_used": fetched["scenes_used"], "dropped": len(fetched["dropped"]), **graph})


@app.command("study")
def lake_study_command(
    out_dir: Annotated[Path, typer.Option(help="The study's folder; run again on it to resume.")],
    lakes: Annotated[
        str,
        typer.Option(help="A GeoJSON FeatureCollection of lake outlines, or a bundled set's name."),
    ] = "natural-earth-north-america",
    min_km: Annotated[float, typer.Option(help="Smallest bounding-box side kept, km.")] = 1.0,
    max_km: Annotated[float, typer.Option(help="Largest bounding-box side kept, km.")] = 10.0,
    max_lakes: Annotated[
        int | None, typer.Option(min=1, help="Only the first N lakes that pass.")
    ] = None,
    target_sets: Annotated[int, typer.Option(min=1, max=20, help="Target sets per lake.")] = 5,
    min_targets: Annotated[int, typer.Option(min=1, max=15)] = 2,
    max_targets: Annotated[int, typer.Option(min=1, max=15)] = 10,
    scenes: Annotated[int, typer.Option(min=2, max=60, help="Synthetic scenes per lake.")] = 10,
    time_limit_s: Annotated[float, typer.Option(help="PCCTP-AO* per target set, s.")] = 30.0,
    seed: Annotated[int, typer.Option(help="The same seed, the same targets.")] = 0,
    workers: Annotated[int, typer.Option(min=1, help="Local processes.")] = 2,
    dask_scheduler: Annotated[
        str | None, typer.Option(help="Run the lakes on a Dask cluster: tcp://HOST:PORT.")
    ] = None,
) -> None:
    """The seed paper's batch study over real lake outlines: for each lake, synthetic
    Sentinel-2-like scenes of its outline, the water probability, five target sets, their
    graphs, PCCTP-AO* and the three baselines evaluated exactly. Writes study.csv,
    study.parquet, study.png (its Fig. 8), lakes.geojson and summary.json."""
    from pydantic import ValidationError

    from server.lake_studies.folder import StudyFolder
    from server.lake_studies.outlines import select_lakes
    from server.lake_studies.run import run_lakes
    from server.lake_studies.spec import LakeImagery, LakeStudySpec

    source: str | dict[str, Any] = lakes
    if Path(lakes).suffix.lower() in (".geojson", ".json"):
        try:
            source = json.loads(Path(lakes).read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise VoyageurError(f"--lakes {lakes}: cannot read GeoJSON ({exc})") from None
    try:
        spec = LakeStudySpec(
            lakes=source,
            min_km=min_km,
            max_km=max_km,
            max_lakes=max_lakes,
            imagery=LakeImagery(scenes=scenes),
            target_sets=target_sets,
            min_targets=min_targets,
            max_targets=max_targets,
            time_limit_s=time_limit_s,
            seed=seed,
        )
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "options"
        raise VoyageurError(f"{where}: {first['msg']}") from None
    chosen = select_lakes(spec)
    folder = StudyFolder(out_dir, spec)
    todo = folder.todo(chosen)
    with progress_bar(counted=True) as bar:
        task = bar.add_task("lakes", total=len(chosen), completed=len(chosen) - len(todo))

        def on_lake(result: dict[str, Any]) -> None:
            folder.record(result)
            bar.update(task, advance=1, description=f"{result['name']}: {result['status']}")

        run_lakes(todo, spec, out_dir, on_lake, processes=workers, scheduler=dask_scheduler)
    summary = folder.finish(len(chosen))
    print_json({k: v for k, v in summary.items() if k != "failures"} | {"out_dir": str(out_dir)})
