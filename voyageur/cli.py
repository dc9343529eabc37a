"""The `voyageur` command: plan missions, compare planners, benchmark, run the demo.

Machine-readable results go to stdout as JSON; logs and progress go to stderr, so that other
tools can pipe the output. A user error prints one line naming the problem and exits with 2.
"""

from __future__ import annotations

import json
import statistics
import sys
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.tree import Tree

from shared.errors import VoyageurError
from shared.planning.instance import Instance, load_instance
from shared.planning.policy import Decision, Policy, load_policy, policy_statistics
from voyageur.groups import command_group

__all__ = ["app", "main"]

app = command_group(
    "Mission planning for lake-sampling robot boats: satellite images to stochastic lake "
    "graphs, exact PCCTP-AO* policies, and their execution on the boat.",
    name="voyageur",
    add_completion=False,
    pretty_exceptions_enable=False,
)
plan_app = command_group("Solve PCCTP instances, compare with baselines, benchmark the solver.")
app.add_typer(plan_app, name="plan")


def _add_pipeline_commands() -> None:
    from voyageur.lake_cli import graph_app, lake_app, water_app

    app.add_typer(water_app, name="water")
    app.add_typer(graph_app, name="graph")
    app.add_typer(lake_app, name="lake")
    from voyageur.server_cli import api_app, serve, token_app

    app.add_typer(token_app, name="token")
    app.add_typer(api_app, name="api")
    app.command("serve")(serve)
    from voyageur.sim_cli import sim_app

    app.add_typer(sim_app, name="sim")
    from voyageur.onboard_cli import onboard_app

    app.add_typer(onboard_app, name="onboard")
    from voyageur.perception_cli import perception_app

    app.add_typer(perception_app, name="perception")


_add_pipeline_commands()

err = Console(stderr=True)

InstanceArg = Annotated[
    Path, typer.Argument(help="PCCTP instance JSON (see pcctp/FORMAT.md).", show_default=False)
]
TimeLimit = Annotated[
    float | None,
    typer.Option("--time-limit", min=0.001, help="Seconds; on expiry the best policy and its gap."),
]


def progress_bar(*, counted: bool = False) -> Progress:
    """A progress bar on stderr (stdout carries only results)."""
    columns = [TextColumn("{task.description}"), BarColumn()]
    if counted:
        columns.append(MofNCompleteColumn())
    return Progress(*columns, TimeElapsedColumn(), console=err)


def example_instance_path() -> Path:
    """The bundled example lake instance."""
    return Path(str(resources.files("shared.planning") / "examples" / "example_lake.json"))


def _print_json(payload: Any) -> None:
    sys.stdout.write(json.dumps(payload, indent=None, default=str) + "\n")


def _write_json(path: Path, payload: Any) -> None:
    """Write atomically: a crash never leaves a half-written policy behind."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(payload, indent=1, default=str) + "\n", encoding="utf-8")
    tmp.replace(path)


def _tree(instance: Instance, node: Decision, label: str) -> Tree:
    p_block = {frozenset((e.u, e.v)): e.p_block for e in instance.edges}
    route = " → ".join(str(n) for n in node.path)
    if node.attempt is None:
        return Tree(f"{label}[bold]{route}[/] (home)")
    u, v = node.attempt
    p = p_block[frozenset((u, v))]
    tree = Tree(f"{label}{route}, then try [yellow]{u}–{v}[/]")
    assert node.if_traversable is not None and node.if_blocked is not None
    tree.add(_tree(instance, node.if_traversable, f"[green]open ({1 - p:.2f})[/]: "))
    tree.add(_tree(instance, node.if_blocked, f"[red]blocked ({p:.2f})[/]: "))
    return tree


@plan_app.command("solve")
def plan_solve(
    instance_path: InstanceArg,
    out: Annotated[Path | None, typer.Option("--out", help="Write the policy JSON here.")] = None,
    time_limit: TimeLimit = None,
    start_state: Annotated[
        Path | None,
        typer.Option(
            "--start-state", help="JSON {current, visited, edge_states}: replan mid-mission."
        ),
    ] = None,
    show: Annotated[bool, typer.Option("--show", help="Draw the policy tree on stderr.")] = False,
) -> None:
    """Solve an instance exactly with PCCTP-AO* and print its statistics as one JSON object."""
    from shared.planning.solve import SolveStatus, solve

    instance = load_instance(instance_path)
    state = None
    if start_state is not None:
        try:
            state = json.loads(start_state.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise VoyageurError(f"{start_state}: cannot read the start state ({exc})") from None
    from shared.planning.geometry import cost_warnings

    result = solve(instance, time_limit_s=time_limit, start_state=state)
    if result.status is SolveStatus.INVALID_INPUT:
        raise VoyageurError(result.message)
    if result.message:
        err.print(f"[yellow]note:[/] {escape(result.message)}")
    warnings = cost_warnings(instance)
    for warning in warnings:
        err.print(f"[yellow]warning:[/] {escape(warning)}")
    summary = {**result.summary(), **({"warnings": warnings} if warnings else {})}
    if result.policy is not None:
        statistics = dict(summary)
        if result.statistics is not None:
            statistics["branches"] = [b.as_dict() for b in result.statistics.branches]
        policy_doc = {**result.policy, "statistics": statistics}
        if out is not None:
            _write_json(out, policy_doc)
            err.print(f"policy written to {out}")
        if show:
            err.print(_tree(instance, Policy.model_validate(result.policy).root, ""))
    _print_json(summary)
    if result.status is SolveStatus.INFEASIBLE:
        raise typer.Exit(1)


@plan_app.command("compare")
def plan_compare(instance_path: InstanceArg, time_limit: TimeLimit = None) -> None:
    """Expected cost and expected regret of PCCTP and the greedy, TSP and CR baselines."""
    from shared.planning.evaluate import compare

    _print_json(compare(load_instance(instance_path), time_limit_s=time_limit).summary())


@plan_app.command("check")
def plan_check(instance_path: InstanceArg, policy_path: Path) -> None:
    """Walk a policy in every world, check each step is legal, and recompute its cost."""
    from shared.planning.policy import world_outcomes

    instance = load_instance(instance_path)
    policy = load_policy(policy_path)
    outcomes = list(world_outcomes(instance, policy))
    expected = sum(o.probability * o.cost for o in outcomes)
    stats = policy_statistics(instance, policy)
    _print_json(
        {
            "valid": True,
            "worlds": len(outcomes),
            "expected_cost": expected,
            "stated_expected_cost": policy.expected_cost,
            "contingencies": stats.contingencies,
            "depth": stats.depth,
        }
    )


@plan_app.command("example")
def plan_example(
    out: Annotated[Path, typer.Option("--out", help="Where to write it.")] = Path(
        "example_lake.json"
    ),
) -> None:
    """Write the bundled example lake instance, a starting point for your own."""
    _write_json(out, json.loads(example_instance_path().read_text(encoding="utf-8")))
    err.print(f"example instance written to {out}")


@plan_app.command("bench")
def plan_bench(
    per_cell: Annotated[int, typer.Option(min=1, help="Instances per (targets, edges) size.")] = 3,
    max_edges: Annotated[int, typer.Option(min=1, max=16)] = 10,
    max_targets: Annotated[int, typer.Option(min=2, max=12)] = 10,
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
) -> None:
    """Benchmark PCCTP-AO* on a seeded suite of lake instances (single thread)."""
    from server.figures import plot_bench
    from shared.planning.bench import run_bench, summarise
    from shared.planning.generator import SuiteSpec, generate_suite

    spec = SuiteSpec(max_edges=max_edges, max_targets=max_targets, per_cell=per_cell, seed=seed)
    suite = generate_suite(spec)
    with progress_bar(counted=True) as bar:
        task = bar.add_task("solving", total=len(suite))
        records = run_bench(
            suite,
            time_limit_s=time_limit,
            dp_max_edges=dp_max_edges,
            repeats=repeats,
            progress=lambda r: bar.update(task, advance=1, description=f"solving {r.name}"),
        )
    summary = summarise(records)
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
    summary["suite"] = {
        "seed": seed,
        "per_cell": per_cell,
        "max_edges": max_edges,
        "max_targets": max_targets,
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_json(out_dir / "records.json", [r.__dict__ for r in records])
    _write_json(out_dir / "summary.json", summary)
    plot = plot_bench(records, out_dir / "solve_times.png")
    err.print(f"records, summary and {plot} written to {out_dir}")
    mismatches = summary["dp_checked"] - summary["dp_agree"]
    _print_json({k: v for k, v in summary.items() if k not in {"worst", "median_seconds_by_size"}})
    if mismatches:
        err.print(f"[red]{mismatches} instances disagree with exhaustive DP[/]")
        raise typer.Exit(1)


@plan_app.command("study")
def plan_study(
    per_cell: Annotated[int, typer.Option(min=1, help="Instances per (targets, edges) size.")] = 2,
    max_edges: Annotated[int, typer.Option(min=1, max=16)] = 8,
    max_targets: Annotated[int, typer.Option(min=2, max=12)] = 8,
    seed: Annotated[int, typer.Option(help="Suite seed: the same seed, the same suite.")] = 7,
    time_limit: TimeLimit = None,
    processes: Annotated[int, typer.Option(min=1, help="Local processes to use.")] = 2,
    out_dir: Annotated[Path, typer.Option(help="Where the table and plot go.")] = Path(
        "artifacts/study"
    ),
) -> None:
    """Expected regret of PCCTP and the baselines over a suite (the seed paper's Fig. 8)."""
    from server.studies import StudySpec, regret_csv, regret_plot, run_study, suite_documents
    from shared.planning.evaluate import study_summary

    documents = suite_documents(
        StudySpec(max_edges=max_edges, max_targets=max_targets, per_cell=per_cell, seed=seed)
    )
    with progress_bar(counted=True) as bar:
        task = bar.add_task("comparing", total=len(documents))
        rows = run_study(
            documents,
            processes=processes,
            time_limit_s=time_limit,
            progress=lambda done, total: bar.update(task, completed=done),
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "regret.csv").write_text(regret_csv(rows), encoding="utf-8")
    plot = regret_plot(rows, out_dir / "regret_by_targets.png")
    err.print(f"{out_dir / 'regret.csv'} and {plot} written")
    summary = study_summary(rows)
    _print_json({k: v for k, v in summary.items() if k != "mean_regret_by_targets"})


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
        from voyageur.live_demo import live_demo

        _print_json(live_demo(out_dir, port, speedup, exit_when_done))
        return
    from server.figures import plot_policy
    from shared.planning.evaluate import compare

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
    err.print(_tree(instance, policy.root, ""))
    for branch in sorted(stats.branches, key=lambda b: -b.probability):
        outcome = (
            ", ".join(f"{u}–{v} {'open' if ok else 'blocked'}" for u, v, ok in branch.outcomes)
            or "no attempts"
        )
        err.print(f"  p = {branch.probability:.3f}  cost {branch.cost:10,.1f}  ({outcome})")
    _write_json(out_dir / "policy.json", {**best.policy, "statistics": stats.as_dict()})
    picture = plot_policy(
        instance,
        policy,
        out_dir / "policy.png",
        title=f"PCCTP-AO* policy, expected cost {best.expected_cost:,.0f} m",
    )
    err.print(f"policy and map written to {out_dir / 'policy.json'} and {picture}")
    for name, result in comparison.methods.items():
        err.print(
            f"  {name:7s} expected cost {result.expected_cost:10,.1f}   regret "
            f"{100 * result.relative_regret:5.2f} %"
        )
    _print_json(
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

    lake = write_synthetic_lake(out_dir / "lake", size=400, scenes=12)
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


def main(argv: list[str] | None = None) -> None:
    """Entry point: user errors become one clear line on stderr and exit status 2."""
    try:
        app(args=argv, prog_name="voyageur")
    except VoyageurError as exc:
        err.print(f"[red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
        sys.exit(2)
