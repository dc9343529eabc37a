"""`voyageur bench`: every benchmark, each printing its figures (median and spread) as JSON.

Figures are for the machine they ran on; docs/benchmarks.md says which machine gave each.
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Annotated, Any

import typer

from shared.errors import VoyageurError
from voyageur.commands.perception import Scales
from voyageur.commands.plan import TimeLimit
from voyageur.console import (
    command_group,
    err,
    example_instance_path,
    frame_size,
    print_json,
    progress_bar,
    write_json,
)

__all__ = ["app", "spread", "timed_ms"]

app = command_group("Benchmarks: planner, lake pipeline, API, simulator, local stack, perception.")


def spread(values: list[float], digits: int = 3, unit: str = "") -> dict[str, float]:
    """Median, min and max, rounded; `unit` is appended to each key (`median_ms`)."""
    suffix = f"_{unit}" if unit else ""
    return {
        f"median{suffix}": round(statistics.median(values), digits),
        f"min{suffix}": round(min(values), digits),
        f"max{suffix}": round(max(values), digits),
    }


def timed_ms(fn: Callable[[], Any], runs: int, digits: int = 3) -> dict[str, float]:
    """`fn` once to warm up, then `runs` timed calls: milliseconds, median and spread."""
    fn()
    samples = []
    for _ in range(runs):
        began = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - began) * 1e3)
    return spread(samples, digits, "ms")


@app.command("planner")
def plan_bench(
    per_cell: Annotated[int, typer.Option(min=1, help="Instances per (targets, edges) size.")] = 3,
    max_edges: Annotated[int, typer.Option(min=1, max=20)] = 10,
    max_targets: Annotated[int, typer.Option(min=2, max=15)] = 10,
    seed: Annotated[int, typer.Option(help="Suite seed: the same seed, the same suite.")] = 2023,
    dp_max_edges: Annotated[
        int, typer.Option(help="Cross-check with DP up to this many stochastic edges.")
    ] = 5,
    time_limit: TimeLimit = None,
    repeats: Annotated[
        int, typer.Option(min=1, help="Solve each instance this often; keep the fastest.")
    ] = 1,
    out_dir: Annotated[Path, typer.Option(help="Where records, summary and plot go.")] = Path(
        "artifacts/bench"
    ),
    instances: Annotated[
        Path | None,
        typer.Option(
            help="Solve these instead of the generated suite: a folder (every *.json under "
            "it that is an instance, e.g. a lake study's folder) or one instance file.",
            exists=True,
        ),
    ] = None,
    reference: Annotated[
        bool,
        typer.Option(
            help="Also solve the suite with the Python reference search and report the "
            "speed-up and agreement (slower: about a minute for the default suite)."
        ),
    ] = True,
) -> None:
    """Benchmark PCCTP-AO* on a seeded suite of lake instances (single thread).

    Reports median, p90, p99 and max seconds, expansions and the time per expansion, first
    for the compiled core, then, in the same run, for the Python reference search."""
    from server.figures import plot_bench
    from shared.planning.bench import compare_engines, run_bench, summarise
    from shared.planning.generator import SuiteSpec, generate_suite

    if instances is None:
        spec = SuiteSpec(max_edges=max_edges, max_targets=max_targets, per_cell=per_cell, seed=seed)
        suite = generate_suite(spec)
    else:
        suite = _instances_under(instances)
    with progress_bar(counted=True) as bar:
        task = bar.add_task("solving", total=len(suite))
        records = run_bench(
            suite,
            time_limit_s=time_limit,
            dp_max_edges=dp_max_edges,
            repeats=repeats,
            progress=lambda r: bar.update(task, advance=1, description=f"solving {r.name}"),
        )
        reference_records = []
        if reference:
            again = bar.add_task("python reference", total=len(suite))
            reference_records = run_bench(
                suite,
                time_limit_s=time_limit,
                repeats=repeats,
                engine="python",
                dp=False,
                progress=lambda r: bar.update(
                    again, advance=1, description=f"python reference {r.name}"
                ),
            )
    summary = summarise(records)
    summary["engine"] = records[0].engine if records else None
    if reference_records:
        summary["python_reference"] = compare_engines(records, reference_records)
    summary["repeats"] = repeats
    if time_limit is not None:
        # How well the solver keeps its limit: whole solves, the policy written out included.
        stopped = [r.seconds_max for r in records if r.status != "exact"]
        summary["time_limit"] = {
            "limit_s": time_limit,
            "stopped_by_it": len(stopped),
            "worst_s": max((r.seconds_max for r in records), default=0.0),
            "median_stopped_s": statistics.median(stopped) if stopped else None,
        }
    summary["suite"] = (
        {"seed": seed, "per_cell": per_cell, "max_edges": max_edges, "max_targets": max_targets}
        if instances is None
        else {"instances": str(instances)}
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / "records.json", [r.__dict__ for r in records])
    if reference_records:
        write_json(out_dir / "python_records.json", [r.__dict__ for r in reference_records])
    write_json(out_dir / "summary.json", summary)
    plot = plot_bench(records, out_dir / "solve_times.png", reference_records)
    err.print(f"records, summary and {plot} written to {out_dir}")
    mismatches = summary["dp_checked"] - summary["dp_agree"]
    print_json({k: v for k, v in summary.items() if k not in {"worst", "median_seconds_by_size"}})
    if mismatches:
        err.print(f"[red]{mismatches} instances disagree with exhaustive DP[/]")
        raise typer.Exit(1)


def _instances_under(where: Path) -> list[Any]:
    """Every instance file at or under `where`, named by its path; other JSON is skipped."""
    from shared.errors import InstanceError
    from shared.planning.instance import Instance

    files = [where] if where.is_file() else sorted(where.rglob("*.json"))
    found = []
    for path in files:
        try:
            document = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if not isinstance(document, dict) or not {"nodes", "edges", "start"} <= document.keys():
            continue
        name = str(path.relative_to(where)) if where.is_dir() else path.name
        try:
            found.append(Instance.parse({**document, "name": name}))
        except InstanceError as exc:
            raise VoyageurError(f"{path}: {exc}") from exc
    if not found:
        raise VoyageurError(
            f"{where}: no PCCTP instance files (JSON with nodes, edges and start) found; "
            "give a folder of instances or one instance file"
        )
    return found


@app.command("lake")
def lake_bench_command(
    size: Annotated[int, typer.Option(min=100, help="Pixels per side (10 m).")] = 1000,
    scenes: Annotated[int, typer.Option(min=1)] = 40,
    nodes: Annotated[int, typer.Option(min=2, help="Nodes for the all-pairs timing.")] = 30,
    repeats: Annotated[int, typer.Option(min=1)] = 3,
    out_dir: Annotated[Path | None, typer.Option(help="Keep the synthetic lake here.")] = None,
) -> None:
    """Time mask + graph on a synthetic area, and all-pairs paths between many nodes."""
    import tempfile

    import numpy as np

    from server.graph.build import build_graph
    from server.imagery.grid import Grid
    from server.imagery.rasters import read_probability
    from server.imagery.stac import SceneQuery, seasonal_windows
    from server.imagery.synthetic import write_synthetic_lake
    from server.pipeline import fetch_water

    root = out_dir if out_dir else Path(tempfile.mkdtemp(prefix="voyageur-bench-"))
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

    # The last run's masks against SCL's water class and NDWI > 0, per scene (valid pixels).
    used = json.loads((root / f"run{repeats - 1}" / "scenes.json").read_text(encoding="utf-8"))
    water_iou = {
        key: spread([s[key] for s in used["scenes"] if key in s], 4)
        for key in ("iou_scl_water", "iou_ndwi_gt_0")
        if any(key in s for s in used["scenes"])
    }
    print_json(
        {
            "size_px": size,
            "scenes": scenes,
            "repeats": repeats,
            "methods": sorted({s["method"] for s in used["scenes"]}),
            "water_iou": water_iou,
            "fetch_and_mask_s": spread(mask_s),
            "graph_s": spread(graph_s),
            "mask_plus_graph_s": spread([a + b for a, b in zip(mask_s, graph_s, strict=True)]),
            "all_pairs_s": spread(pairs_s),
            "nodes": nodes,
        }
    )


def _study_on_dask(
    workers: int, lakes: list[Any], spec: Any, folder_path: Path
) -> tuple[dict[str, Any], dict[str, Any]]:
    """One timed lake study on a fresh local Dask cluster: its figures and its summary."""
    import shutil

    from distributed import Client, LocalCluster

    from server.lake_studies.folder import StudyFolder
    from server.lake_studies.run import run_lakes

    shutil.rmtree(folder_path, ignore_errors=True)
    folder = StudyFolder(folder_path, spec)
    seconds: list[float] = []
    with (
        LocalCluster(  # type: ignore[no-untyped-call]
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,  # type: ignore[no-untyped-call]
        progress_bar(counted=True) as bar,
    ):
        task = bar.add_task(f"{workers} Dask worker(s)", total=len(lakes))

        def on_lake(result: dict[str, Any]) -> None:
            folder.record(result)
            seconds.append(float(result.get("seconds", 0.0)))
            bar.update(task, advance=1)

        began = time.perf_counter()
        run_lakes(lakes, spec, folder_path, on_lake, scheduler=client)
        wall = time.perf_counter() - began
    summary = folder.finish(len(lakes))
    run = {
        "workers": workers,
        "wall_s": round(wall, 1),
        "lakes_per_minute": round(len(lakes) / wall * 60, 2),
        "lake_seconds": spread(seconds, 2),
        "lakes_failed": summary["lakes_failed"],
    }
    return run, summary


@app.command("lake-study")
def lake_study_bench(
    out_dir: Annotated[Path, typer.Option(help="One fresh study folder per worker count.")],
    workers: Annotated[
        str, typer.Option(help="Dask worker counts to run the same study with, e.g. 1,2.")
    ] = "1,2",
    max_lakes: Annotated[
        int | None, typer.Option(min=1, help="Only the first N bundled lakes (all 185).")
    ] = None,
) -> None:
    """The whole lake-study pipeline over the bundled outlines, five target sets each (2-10
    targets), on a local Dask cluster of each worker count (one process, one thread each):
    lakes per minute, the scaling ratio, and the study's Fig. 8 table."""
    from server.lake_studies.outlines import select_lakes
    from server.lake_studies.spec import LakeStudySpec

    try:
        counts = [int(v) for v in workers.split(",")]
    except ValueError:
        raise VoyageurError(f"--workers {workers!r}: expected counts like 1,2") from None
    spec = LakeStudySpec(max_lakes=max_lakes)
    lakes = select_lakes(spec)
    report: dict[str, Any] = {"lakes": len(lakes), "runs": []}
    summary: dict[str, Any] = {}
    for n in counts:
        run, summary = _study_on_dask(n, lakes, spec, out_dir / f"workers-{n}")
        report["runs"].append(run)
    if len(report["runs"]) > 1:
        one, most = report["runs"][0], report["runs"][-1]
        report["scaling"] = round(most["lakes_per_minute"] / one["lakes_per_minute"], 2)
    report["study"] = {k: v for k, v in summary.items() if k != "failures"}
    write_json(out_dir / "bench.json", report)
    print_json(report)


@app.command("water")
def water_bench_command(
    scene: Annotated[Path, typer.Argument(help="A multi-band scene GeoTIFF.")],
    green_band: Annotated[int, typer.Option(help="1-based band number of green (B03).")],
    nir_band: Annotated[int, typer.Option(help="1-based band number of near infrared (B08).")],
    swir_band: Annotated[
        int | None, typer.Option(help="1-based band number of shortwave infrared (B11).")
    ] = None,
    scl_band: Annotated[
        int | None, typer.Option(help="1-based band number of the SCL classes, if it has one.")
    ] = None,
    reference: Annotated[
        Path | None,
        typer.Option(help="Reference water: a raster (any grid) or a GeoJSON of polygons."),
    ] = None,
    reference_water: Annotated[
        int | None,
        typer.Option(help="The reference raster's water class (default: any non-zero value)."),
    ] = None,
    out_dir: Annotated[Path, typer.Option(help="Where scores.json and the map go.")] = Path(
        "artifacts/bench-water"
    ),
) -> None:
    """Score every water mask of a scene: water IoU against NDWI > 0, SCL and a reference."""
    from rich.table import Table

    from server.water.score import plot_scores, score_scene

    scores = score_scene(
        scene,
        green_band,
        nir_band,
        swir_band=swir_band,
        scl_band=scl_band,
        reference=reference,
        reference_water=reference_water,
    )
    table = Table(title=f"water IoU, {scene.name} ({scores.valid_px:,} valid px)")
    table.add_column("mask")
    table.add_column("water px", justify="right")
    for name, count in scores.references.items():
        table.add_column(f"vs {name} ({count:,} px)", justify="right")
    for score in scores.scores:
        table.add_row(
            score.name,
            f"{score.water_px:,}",
            *(
                f"{score.iou[r]:.3f} (-{score.missed_px[r]:,} +{score.false_px[r]:,})"
                for r in scores.references
            ),
        )
    err.print(table)
    err.print("(-missed +invented water pixels)")
    summary = scores.summary()
    write_json(out_dir / "scores.json", summary)
    picture = plot_scores(scores, out_dir / "water_masks.png")
    err.print(f"scores and {picture} written to {out_dir}")
    print_json(summary)


@app.command("api")
def api_bench(
    clients: Annotated[
        list[int] | None,
        typer.Option(min=1, max=2000, help="Concurrent clients; repeat for several counts."),
    ] = None,
    family: Annotated[
        list[str] | None,
        typer.Option(help="Route families: policy, states, areas, live; repeat. Default all."),
    ] = None,
    database_url: Annotated[
        str | None,
        typer.Option(
            help="A PostgreSQL URL: the bench creates a database of its own there and drops "
            "it after. Default: SQLite in a temporary folder."
        ),
    ] = None,
    api_processes: Annotated[
        int, typer.Option(min=1, max=8, help="Server processes (uvicorn workers).")
    ] = 1,
    duration_s: Annotated[
        float, typer.Option(min=1, max=120, help="Seconds of load per run (with wrk).")
    ] = 10,
    states: Annotated[
        int, typer.Option(min=0, max=100_000, help="States stored before the load.")
    ] = 300,
) -> None:
    """Each route family under a crowd on loopback: p50/p99, errors, a probe on another
    route, the first request after, the server's memory."""
    from shared.planning.instance import load_instance
    from voyageur import loadtest

    def said(run: dict[str, Any]) -> None:
        latency = run.get("latency_ms") or run.get("delay_ms") or {}
        err.print(
            f"{run['family']:>6} x {run['clients']:<5} p50 {latency.get('median', '-')} ms, "
            f"p99 {latency.get('p99', '-')} ms, errors {run.get('errors', run.get('missed'))}"
        )

    result = loadtest.bench_api(
        load_instance(example_instance_path()),
        families=tuple(family or loadtest.FAMILIES),
        clients=tuple(clients or (16, 200)),
        database_url=database_url,
        server_processes=api_processes,
        duration_s=duration_s,
        states=states,
        on_result=said,
    )
    print_json(result)


@app.command("plan-latency")
def plan_latency_bench(
    targets: Annotated[
        list[int] | None, typer.Option(min=1, max=12, help="Targets per mission (repeat).")
    ] = None,
    runs: Annotated[int, typer.Option(min=1, max=200, help="Plans timed per mission.")] = 10,
    think_s: Annotated[
        float, typer.Option(min=0, max=60, help="Seconds between an answer and the next click.")
    ] = 2.0,
    cold: Annotated[
        bool, typer.Option(help="No warm job process: each job imports from scratch.")
    ] = False,
) -> None:
    """Seconds from *Plan* to the policy in hand, on the demo lake with a real server."""
    from voyageur.plan_latency import bench_plan_latency

    result = bench_plan_latency(
        targets or [3, 12],
        runs,
        think_s=think_s,
        warm_job_process=not cold,
        progress=lambda message: err.print(message, highlight=False),
    )
    print_json(result)


@app.command("sim")
def sim_bench(
    length_m: Annotated[float, typer.Option(help="Expected mission length to scale to.")] = 3000.0,
    runs: Annotated[int, typer.Option(min=1, max=100)] = 7,
) -> None:
    """How much faster than real time a whole mission simulates (bundled lake, scaled)."""
    from onboard.executor.mission import MissionMap
    from onboard.sim.run import Simulation
    from onboard.sim.world import World
    from shared.planning.instance import Instance, scaled
    from shared.planning.policy import Policy
    from shared.planning.solve import solve

    base = json.loads(example_instance_path().read_text(encoding="utf-8"))
    first = solve(base)
    assert first.expected_cost is not None
    document = scaled(base, length_m / first.expected_cost)
    result = solve(document)
    assert result.policy is not None
    mission = MissionMap.build(Instance.parse(document))
    factors, distances, sim_s, wall_s = [], [], [], []
    with progress_bar(counted=True) as bar:
        task = bar.add_task("missions", total=runs)
        for seed in range(runs):
            world = World.sample(mission, seed)
            began = time.perf_counter()
            o = Simulation(Policy.parse(result.policy), mission, world, seed=seed).run()
            wall = time.perf_counter() - began
            factors.append(o.sim_time_s / wall)
            distances.append(o.distance_m)
            sim_s.append(o.sim_time_s)
            wall_s.append(wall)
            bar.advance(task)
    print_json(
        {
            "runs": runs,
            "expected_length_m": round(result.expected_cost or 0.0, 1),
            "median_distance_m": round(statistics.median(distances), 1),
            "median_sim_time_s": round(statistics.median(sim_s), 1),
            "median_wall_s": round(statistics.median(wall_s), 3),
            "speed_factor": spread(factors, digits=0),
        }
    )


@app.command("local")
def sim_local_bench(
    runs: Annotated[int, typer.Option(min=3, max=1000, help="Timed repetitions of each.")] = 30,
) -> None:
    """The local stack's speed on one core, against its targets.

    Grid update (5 ms), sonar detection (2 ms), MPC solve (10 ms) and Lateral BIT*'s first
    solution around a rock (200 ms)."""
    import math

    import numpy as np

    from onboard.control.mpc import MPC
    from onboard.mapping.grid import OccupancyGrid
    from onboard.perception.sonar import detect
    from onboard.planning.lateral_bit import LateralBIT, Window
    from onboard.sim.sensors import CameraModel
    from onboard.sim.sonar import ping360_scan
    from onboard.sim.world import Obstacle

    rng = np.random.default_rng(0)
    rock = Obstacle(15.0, 0.5, 3.0)

    grid = OccupancyGrid(sensors=("camera", "sonar", "contact"))
    hits, misses = CameraModel().scan(0.0, 0.0, 0.0, [rock], rng)

    def grid_update() -> None:
        grid.follow(0.1, 0.0)
        grid.decay(0.1)
        grid.integrate("camera", (0.0, 0.0), hits, misses)
        grid.obstacles(2.0)

    scan = ping360_scan(0.0, 0.0, 0.0, [rock], rng)
    mpc = MPC()
    path = [(float(x), 0.5 * math.sin(x / 5)) for x in np.arange(0, 40, 1.0)]

    def blocked(xy: Any) -> Any:
        return np.hypot(xy[:, 0] - rock.x, xy[:, 1] - rock.y) < rock.radius_m + 1.0

    firsts: list[float] = []

    def first_solution() -> None:
        planner = LateralBIT([(0.0, 0.0), (100.0, 0.0)], seed=len(firsts))
        planner.reset((30.0, 0.0), Window(-5.0, 35.0, -15.0, 15.0))
        result = planner.plan((0.0, 0.0), blocked)
        assert result.solved, result.status
        firsts.append(result.first_solution_s * 1e3)

    with progress_bar() as bar:
        task = bar.add_task("benchmarks", total=4)
        out = {"grid_update_camera_48_rays": timed_ms(grid_update, runs)}
        bar.advance(task)
        out["sonar_detection_per_scan"] = timed_ms(lambda: detect(scan, 20.0), runs)
        bar.advance(task)
        out["mpc_solve"] = timed_ms(lambda: mpc.command(path, (0.0, 0.2, 0.05), 1.0), runs)
        bar.advance(task)
        timed_ms(first_solution, runs)
        out["lateral_bit_first_solution"] = spread(firsts, 2, "ms")
        bar.advance(task)
    print_json({"runs": runs, **out})


@app.command("perception")
def perception_bench(
    model: Annotated[
        Path | None, typer.Option(help="ONNX model (default: the shipped one).")
    ] = None,
    sizes: Annotated[list[str] | None, typer.Option("--size", help="Frame sizes.")] = None,
    runs: Annotated[int, typer.Option(min=3, max=1000)] = 30,
    scales: Scales = None,
) -> None:
    """Inference time per frame with onnxruntime on one CPU thread.

    Over the model's test-time scales, and in one pass at the frame's size."""
    import cv2
    import numpy as np

    from onboard.perception.samples import sample_frame
    from onboard.perception.segmentation.runtime import WaterSegmenter, model_info
    from onboard.perception.segmentation.train import read_rgb

    try:
        segmenter = WaterSegmenter(model, scales=scales)  # one session, timed at every size
    except FileNotFoundError as exc:
        raise VoyageurError(str(exc)) from exc

    out, single, refined = {}, {}, {}
    real = read_rgb(sample_frame())
    chosen = segmenter.scales
    for text in sizes or ["320x240", "640x480"]:
        w, h = frame_size(text, "--size")
        # Run the network at the frame's own size, as a camera at that resolution would.
        segmenter.size = (w, h)
        segmenter.refine = False
        noise = np.random.default_rng(0).integers(0, 255, (h, w, 3), dtype=np.uint8)
        out[text] = timed_ms(partial(segmenter.predict, noise), runs, 2)
        segmenter.scales = (1.0,)
        single[text] = timed_ms(partial(segmenter.predict, noise), runs, 2)
        segmenter.scales = chosen
        # The refinement's segments depend on the picture: time it on a real frame.
        segmenter.refine = True
        resized = np.asarray(cv2.resize(real, (w, h), interpolation=cv2.INTER_AREA), np.uint8)
        refined[text] = timed_ms(partial(segmenter.predict, resized), runs, 2)
    print_json(
        {
            "model": model_info(segmenter.path),
            "scales": list(chosen),
            "onnxruntime_1_thread": out,
            "one_pass_at_the_frame_size": single,
            "with_refine_real_frame": refined,
        }
    )
