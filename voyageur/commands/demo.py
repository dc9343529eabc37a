"""`voyageur demo`: the whole product on a synthetic lake, offline."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from voyageur.commands.plan import policy_tree
from voyageur.console import err, example_instance_path, print_json, progress_bar, write_json

if TYPE_CHECKING:
    from shared.planning.instance import Instance

__all__ = ["app"]

app = typer.Typer(rich_markup_mode="markdown", add_completion=False)


@app.command("demo")
def demo(
    out_dir: Annotated[Path, typer.Option(help="Where every step writes.")] = Path(
        "artifacts/demo"
    ),
    example: Annotated[
        bool, typer.Option("--example", help="Only plan the bundled example instance.")
    ] = False,
    serve: Annotated[
        bool,
        typer.Option(
            "--serve",
            help="The whole product live: server, web map, a planned mission and a simulated "
            "boat sailing it.",
        ),
    ] = False,
    port: Annotated[int, typer.Option(help="--serve: the server's port.")] = 8000,
    speedup: Annotated[float, typer.Option(help="--serve: simulated seconds per second.")] = 20.0,
    exit_when_done: Annotated[
        bool, typer.Option(help="--serve: stop when the boat is home.")
    ] = False,
) -> None:
    """Satellite scenes to a policy, on a synthetic lake.

    Its scenes are fetched from a local STAC catalogue, masked, turned into a stochastic lake
    graph and planned with PCCTP-AO*. With --serve, the same on the server, then a simulated
    boat sails it live."""
    if serve:
        from voyageur.commands.live_demo import live_demo

        print_json(live_demo(out_dir, port, speedup, exit_when_done))
        return
    from server.figures import plot_policy
    from shared.planning.evaluate import compare
    from shared.planning.instance import load_instance
    from shared.planning.policy import Policy, policy_statistics

    out_dir.mkdir(parents=True, exist_ok=True)
    instance = load_instance(example_instance_path()) if example else _demo_lake(out_dir)
    err.print(
        f"[bold]Planning {getattr(instance, 'name', 'the lake')}[/]: "
        f"{len(instance.targets)} targets, {len(instance.stochastic_edges)} stochastic edges"
    )
    comparison = compare(instance)
    best = comparison.methods["pcctp"]
    policy = Policy.model_validate(best.policy)
    stats = policy_statistics(instance, policy)
    err.print(policy_tree(instance, policy.root))
    for branch in sorted(stats.branches, key=lambda b: -b.probability):
        outcome = (
            ", ".join(f"{u}–{v} {'open' if ok else 'blocked'}" for u, v, ok in branch.outcomes)
            or "no attempts"
        )
        err.print(f"  p = {branch.probability:.3f}  cost {branch.cost:10,.1f}  ({outcome})")
    write_json(out_dir / "policy.json", {**best.policy, "statistics": stats.as_dict()})
    water = None
    graph_geojson = None
    if not example:
        from server.imagery.rasters import read_probability

        probability, grid = read_probability(out_dir / "water_probability.tif")
        water = (probability, grid.wgs84_bounds())
        graph_geojson = json.loads((out_dir / "graph.geojson").read_text(encoding="utf-8"))
    picture = plot_policy(
        instance,
        policy,
        out_dir / "policy.png",
        title=f"PCCTP-AO* policy, expected cost {best.expected_cost:,.0f} m",
        water=water,
        graph_geojson=graph_geojson,
    )
    err.print(f"policy and map written to {out_dir / 'policy.json'} and {picture}")
    for name, result in comparison.methods.items():
        err.print(
            f"  {name:7s} expected cost {result.expected_cost:10,.1f}   regret "
            f"{100 * result.relative_regret:5.2f} %"
        )
    print_json(
        {
            "expected_cost": best.expected_cost,
            "contingencies": stats.contingencies,
            "depth": stats.depth,
            "comparison": comparison.summary(),
        }
    )


def _demo_lake(out_dir: Path) -> Instance:
    """Write the synthetic lake, fetch its scenes, mask water and build the lake graph."""
    from server.imagery.stac import SceneQuery, seasonal_windows
    from server.imagery.synthetic import write_synthetic_lake
    from server.pipeline import build_lake_graph, fetch_water
    from shared.planning.instance import Instance, load_instance

    lake = write_synthetic_lake(out_dir / "lake", size=400, scenes=12, canal=True)
    truth = lake.truth
    err.print(f"synthetic lake: 12 Sentinel-2-like scenes in {lake.catalog}")
    query = SceneQuery(
        aoi=truth["bbox"], windows=seasonal_windows(range(2019, 2023)), max_cloud_cover=90
    )
    with progress_bar() as bar:
        task = bar.add_task("fetching", total=1.0)
        fetched = fetch_water(
            query,
            out_dir,
            catalog=lake.catalog,
            progress=lambda f, m: bar.update(task, completed=f, description=m),
        )
    err.print(
        f"water probability from {fetched['scenes_used']} scenes "
        f"({len(fetched['dropped'])} dropped as cloudy): {out_dir / 'water_probability.png'}"
    )
    graph = build_lake_graph(
        out_dir / "water_probability.tif",
        tuple(truth["start"]),
        [tuple(t) for t in truth["targets"]],
        out_dir,
    )
    err.print(
        f"lake graph: {graph['nodes']} nodes, {graph['pinch_edges']} pinch point(s), "
        f"{graph['windy_edges']} windy edge(s): {out_dir / 'graph.png'}"
    )
    instance = load_instance(out_dir / "instance.json")
    return Instance.model_validate(
        {**instance.model_dump(exclude_none=True), "name": "synthetic lake"}
    )
