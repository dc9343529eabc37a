"""`voyageur plan`: solve PCCTP instances exactly, check policies, compare with baselines."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.markup import escape

from shared.errors import VoyageurError
from voyageur.console import (
    command_group,
    err,
    example_instance_path,
    print_json,
    progress_bar,
    write_json,
)

if TYPE_CHECKING:
    from rich.tree import Tree

    from shared.planning.instance import Instance
    from shared.planning.policy import Decision

__all__ = ["TimeLimit", "app"]

app = command_group("Solve PCCTP instances exactly, check policies, compare with the baselines.")

InstanceArg = Annotated[
    Path, typer.Argument(help="PCCTP instance JSON (see pcctp/FORMAT.md).", show_default=False)
]
TimeLimit = Annotated[
    float | None,
    typer.Option(
        "--time-limit-s", min=0.001, help="Seconds; on expiry the best policy and its gap."
    ),
]


def policy_tree(instance: Instance, node: Decision, label: str = "") -> Tree:
    """The policy as a tree of routes and attempts, for the terminal."""
    from rich.tree import Tree

    p_block = {frozenset((e.u, e.v)): e.p_block for e in instance.edges}
    route = " → ".join(str(n) for n in node.path)
    if node.attempt is None:
        return Tree(f"{label}[bold]{route}[/] (home)")
    u, v = node.attempt
    p = p_block[frozenset((u, v))]
    tree = Tree(f"{label}{route}, then try [yellow]{u}–{v}[/]")
    assert node.if_traversable is not None and node.if_blocked is not None
    tree.add(policy_tree(instance, node.if_traversable, f"[green]open ({1 - p:.2f})[/]: "))
    tree.add(policy_tree(instance, node.if_blocked, f"[red]blocked ({p:.2f})[/]: "))
    return tree


@app.command("solve")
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
    budget_m: Annotated[
        float | None,
        typer.Option(
            "--budget-m",
            min=0.001,
            help="A travel budget (metres, e.g. a battery's range): every branch within it, "
            "the most targets it allows.",
        ),
    ] = None,
    budget_wh: Annotated[
        float | None,
        typer.Option(
            "--budget-wh",
            min=0.001,
            help="The budget as battery energy (Wh), turned into metres by --wh-per-km.",
        ),
    ] = None,
    wh_per_km: Annotated[
        float,
        typer.Option(min=0.001, help="--budget-wh: what a kilometre costs (the boat's figure)."),
    ] = 15.0,
) -> None:
    """Solve an instance exactly with PCCTP-AO* and print its statistics as one JSON object."""
    from shared.planning.instance import load_instance
    from shared.planning.policy import Policy
    from shared.planning.solve import SolveStatus, solve

    instance = load_instance(instance_path)
    state = None
    if start_state is not None:
        try:
            state = json.loads(start_state.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise VoyageurError(f"{start_state}: cannot read the start state ({exc})") from None
    from shared.planning.geometry import cost_warnings

    if budget_m is not None and budget_wh is not None:
        raise typer.BadParameter("give one of --budget-m and --budget-wh", param_hint="--budget-wh")
    if budget_wh is not None:
        budget_m = budget_wh / wh_per_km * 1000.0
    parameters = {} if budget_m is None else {"budget_m": budget_m}
    result = solve(instance, time_limit_s=time_limit, start_state=state, parameters=parameters)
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
            write_json(out, policy_doc)
            err.print(f"policy written to {out}")
        if show:
            err.print(policy_tree(instance, Policy.model_validate(result.policy).root))
    print_json(summary)
    if result.status is SolveStatus.INFEASIBLE:
        raise typer.Exit(1)


@app.command("compare")
def plan_compare(instance_path: InstanceArg, time_limit: TimeLimit = None) -> None:
    """Expected cost and expected regret of PCCTP and the greedy, TSP and CR baselines."""
    from shared.planning.evaluate import compare
    from shared.planning.instance import load_instance

    print_json(compare(load_instance(instance_path), time_limit_s=time_limit).summary())


@app.command("check")
def plan_check(
    instance_path: InstanceArg,
    policy_path: Path,
    budget_m: Annotated[
        float | None,
        typer.Option(
            "--budget-m",
            min=0.001,
            help="The policy was planned under this travel budget: targets may be left, but "
            "every walk must keep within it.",
        ),
    ] = None,
) -> None:
    """Walk a policy in every world, check each step is legal, and recompute its cost."""
    from shared.planning.instance import load_instance
    from shared.planning.policy import branch_outcomes, load_policy, policy_statistics

    instance = load_instance(instance_path)
    policy = load_policy(policy_path)
    # One walk per branch stands for every world that follows it: 2**20 worlds, ~100 walks.
    outcomes = list(branch_outcomes(instance, policy, budget_m=budget_m))
    expected = sum(o.probability * o.cost for o in outcomes)
    stats = policy_statistics(instance, policy)
    print_json(
        {
            "valid": True,
            "worlds": 2 ** sum(1 for e in instance.edges if e.stochastic),
            "branches": len(outcomes),
            "expected_cost": expected,
            "stated_expected_cost": policy.expected_cost,
            "contingencies": stats.contingencies,
            "depth": stats.depth,
            **(
                {"budget_m": budget_m, "longest_walk_m": max(o.cost for o in outcomes)}
                if budget_m is not None
                else {}
            ),
        }
    )


@app.command("example")
def plan_example(
    out: Annotated[Path, typer.Option("--out", help="Where to write it.")] = Path(
        "example_lake.json"
    ),
) -> None:
    """Write the bundled example lake instance, a starting point for your own."""
    write_json(out, json.loads(example_instance_path().read_text(encoding="utf-8")))
    err.print(f"example instance written to {out}")


@app.command("study")
def plan_study(
    per_cell: Annotated[int, typer.Option(min=1, help="Instances per (targets, edges) size.")] = 2,
    max_edges: Annotated[int, typer.Option(min=1, max=20)] = 8,
    max_targets: Annotated[int, typer.Option(min=2, max=15)] = 8,
    seed: Annotated[int, typer.Option(help="Suite seed: the same seed, the same suite.")] = 7,
    time_limit: TimeLimit = None,
    jobs: Annotated[int, typer.Option(min=1, help="Local processes to use.")] = 2,
    out_dir: Annotated[Path, typer.Option(help="Where the table and plot go.")] = Path(
        "artifacts/study"
    ),
    scenarios: Annotated[
        str,
        typer.Option(
            help="none, or water-level: each lake's straits correlated by its water level, "
            "and PCCTP planning as if they were independent judged under that truth too."
        ),
    ] = "none",
) -> None:
    """Expected regret of PCCTP and the baselines over a suite (the seed paper's Fig. 8)."""
    from server.studies import StudySpec, regret_csv, regret_plot, run_study, suite_documents
    from shared.planning.evaluate import study_summary

    if scenarios not in ("none", "water-level"):
        raise typer.BadParameter(
            f"{scenarios!r}; choose none or water-level", param_hint="--scenarios"
        )
    documents = suite_documents(
        StudySpec(
            max_edges=max_edges,
            max_targets=max_targets,
            per_cell=per_cell,
            seed=seed,
            scenarios="water-level" if scenarios == "water-level" else "none",
        )
    )
    with progress_bar(counted=True) as bar:
        task = bar.add_task("comparing", total=len(documents))
        rows = run_study(
            documents,
            processes=jobs,
            time_limit_s=time_limit,
            progress=lambda done, total: bar.update(task, completed=done),
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "regret.csv").write_text(regret_csv(rows), encoding="utf-8")
    plot = regret_plot(rows, out_dir / "regret_by_targets.png")
    err.print(f"{out_dir / 'regret.csv'} and {plot} written")
    summary = study_summary(rows)
    print_json({k: v for k, v in summary.items() if k != "mean_regret_by_targets"})


@app.command("season")
def plan_season(
    instance_path: Annotated[
        Path | None,
        typer.Argument(help="The lake (PCCTP instance JSON); the bundled example by default."),
    ] = None,
    missions: Annotated[int, typer.Option(min=1, max=500, help="Missions in the season.")] = 20,
    strength: Annotated[
        float,
        typer.Option(
            min=0.01, help="The satellite estimate's weight, in observations (the prior)."
        ),
    ] = 4.0,
    truth: Annotated[
        list[str] | None,
        typer.Option(
            help="U-V=P: a passage's true blocking probability (repeat); the others are drawn "
            "from --seed."
        ),
    ] = None,
    seed: Annotated[int, typer.Option(help="Draws the truth and each day's world.")] = 1,
    time_limit: TimeLimit = 30.0,
    out_dir: Annotated[Path, typer.Option(help="Where the table and plot go.")] = Path(
        "artifacts/season"
    ),
) -> None:
    """A simulated season: each mission plans with what the ones before it learnt of the
    passages (Beta posteriors seeded by the satellite), on a lake whose truth differs."""
    import csv

    from server.figures import plot_season
    from shared.planning.instance import load_instance
    from shared.planning.season import simulate_season, true_probabilities

    instance = load_instance(instance_path or example_instance_path())
    probabilities = true_probabilities(instance, seed)
    for item in truth or []:
        edge, _, value = item.partition("=")
        try:
            p = float(value)
        except ValueError:
            raise typer.BadParameter(
                f"{item!r}: write U-V=P, e.g. 9-10=0.3", param_hint="--truth"
            ) from None
        if edge not in probabilities:
            raise typer.BadParameter(
                f"{edge!r} is not a stochastic edge; choose from {', '.join(probabilities)}",
                param_hint="--truth",
            )
        if not 0 <= p < 1:
            raise typer.BadParameter(f"{item!r}: P must be in [0, 1)", param_hint="--truth")
        probabilities[edge] = p
    with progress_bar(counted=True) as bar:
        task = bar.add_task("sailing the season", total=missions)
        try:
            result = simulate_season(
                instance,
                probabilities,
                missions=missions,
                strength=strength,
                seed=seed,
                time_limit_s=time_limit,
                progress=lambda done, total: bar.update(task, completed=done),
            )
        except ValueError as exc:
            raise VoyageurError(str(exc)) from None
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = result.rows()
    with (out_dir / "season.csv").open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    plot = plot_season(result, out_dir / "season.png")
    err.print(f"{out_dir / 'season.csv'} and {plot} written")
    print_json(
        {
            **result.summary(),
            "truth": result.truth,
            "satellite": result.satellite,
            "posterior": {k: round(v, 4) for k, v in result.posterior.items()},
            "observations": result.observations,
        }
    )
