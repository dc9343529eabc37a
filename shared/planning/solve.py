"""`solve()`: the planner's front door, returning a status, never hanging, never raising for
bad input."""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from shared.errors import InstanceError, StartStateError
from shared.inputs import StrictInput
from shared.planning.aostar import AOStar, SearchStats
from shared.planning.baselines import tsp_rule
from shared.planning.budget import DEFAULT_MAX_STATES, budget_policy, expected_reachable
from shared.planning.compiled import CompiledAOStar, unavailable_reason
from shared.planning.heuristic import CHOICE_SHARE, DEFAULT_TABLE_BUDGET, ClairvoyantBound
from shared.planning.instance import Instance, NodeId, format_validation_error
from shared.planning.model import Action, State, TreeBuilder, TreeTimeout
from shared.planning.policy import Policy, PolicyStatistics, policy_statistics
from shared.planning.problem import BlockingModel, Problem

__all__ = ["EdgeState", "SolveResult", "SolveStatus", "SolverParameters", "StartState", "solve"]


class SolveStatus(StrEnum):
    EXACT = "exact"
    """The policy is optimal."""
    APPROXIMATE = "approximate"
    """The budget ran out: the best complete policy found, with a lower bound and gap."""
    INFEASIBLE = "infeasible"
    """No policy exists (the robot cannot get home from where it is)."""
    INVALID_INPUT = "invalid_input"
    """The instance or start state is malformed; see the message."""


class SolverParameters(StrictInput):
    """Declared, typed solver parameters, so that a stored job can carry them as a dict."""

    model_config = ConfigDict(extra="forbid")

    time_limit_s: float | None = Field(default=None, gt=0, description="wall-clock budget")
    max_expansions: int | None = Field(strict=True, default=None, gt=0, description="search budget")
    table_budget: int | None = Field(
        strict=True,
        default=None,
        ge=1,
        description="work units for the heuristic's tables; by default the solver starts "
        "small and rebuilds a stronger heuristic when the search runs long",
    )
    budget_m: float | None = Field(
        default=None,
        gt=0,
        description="a travel budget (a battery's range): every branch sails at most this; "
        "the policy then visits the most targets it can in expectation, then sails the least",
    )
    engine: Literal["auto", "compiled", "python"] = Field(
        default="auto",
        description="the search core: `compiled` (C++, the default where it applies), or "
        "`python`, the readable reference; `auto` takes the compiled one when it can",
    )


class EdgeState(BaseModel):
    model_config = ConfigDict(extra="forbid")
    u: NodeId
    v: NodeId
    state: Literal["traversable", "blocked"]


class StartState(BaseModel):
    """Where a mission stands, for replanning on the boat."""

    model_config = ConfigDict(extra="forbid")

    current: NodeId
    visited: list[NodeId] = Field(default_factory=list)
    edge_states: list[EdgeState] = Field(default_factory=list)


@dataclass
class SolveResult:
    status: SolveStatus
    message: str = ""
    policy: dict[str, Any] | None = None
    expected_cost: float | None = None
    lower_bound: float | None = None
    statistics: PolicyStatistics | None = None
    dropped_targets: list[NodeId] = field(default_factory=list)
    search: SearchStats = field(default_factory=SearchStats)
    seconds: float = 0.0
    budget_m: float | None = None
    expected_visited: float | None = None
    """Under a budget: the targets the policy visits, in expectation."""
    coverage: float | None = None
    """Under a budget: the expected share of the reachable targets it visits."""
    longest_branch_m: float | None = None

    @property
    def gap(self) -> float | None:
        """Relative distance between the policy's cost and the lower bound."""
        if self.expected_cost is None or self.lower_bound is None:
            return None
        if self.expected_cost <= 0:
            return 0.0
        return max(0.0, (self.expected_cost - self.lower_bound) / self.expected_cost)

    def summary(self) -> dict[str, Any]:
        """The one-line report of `voyageur plan solve`."""
        stats = self.statistics
        return {
            "status": self.status.value,
            "message": self.message,
            "expected_cost": self.expected_cost,
            "lower_bound": self.lower_bound,
            "gap": self.gap,
            "contingencies": stats.contingencies if stats else None,
            "depth": stats.depth if stats else None,
            "dropped_targets": self.dropped_targets,
            "nodes": self.search.nodes,
            "expanded": self.search.expanded,
            "conditioned_edges": self.search.conditioned_edges,
            "restarts": self.search.restarts,
            "engine": self.search.engine,
            "seconds": round(self.seconds, 6),
            **(
                {
                    "budget_m": self.budget_m,
                    "expected_visited": self.expected_visited,
                    "coverage": self.coverage,
                    "longest_branch_m": self.longest_branch_m,
                }
                if self.budget_m is not None
                else {}
            ),
        }


def _root_state(problem: Problem, start: StartState | None) -> State:
    if start is None:
        return State(problem.pos_of[problem.start], 0, 0, 0)
    where = "start_state"
    if start.current not in problem.index:
        raise StartStateError(f"{where}.current: node {start.current!r} is not in the instance")
    visited = 0
    for i, node in enumerate(start.visited):
        if node not in problem.index:
            raise StartStateError(f"{where}.visited[{i}]: node {node!r} is not in the instance")
        visited |= problem.visited_mask([problem.index[node]])
    open_mask = blocked_mask = 0
    for i, es in enumerate(start.edge_states):
        if es.u not in problem.index or es.v not in problem.index:
            raise StartStateError(f"{where}.edge_states[{i}]: unknown node in {es.u!r}-{es.v!r}")
        edge = problem.edge_index(es.u, es.v)
        if edge < 0:
            raise StartStateError(
                f"{where}.edge_states[{i}]: {es.u!r}-{es.v!r} is not a stochastic edge"
            )
        if es.state == "traversable":
            open_mask |= 1 << edge
        else:
            blocked_mask |= 1 << edge
    pos = problem.pos_of[problem.index[start.current]]
    visited |= problem.visited_mask([problem.positions[pos]])
    return State(pos, visited, open_mask, blocked_mask)


BUDGET_SCHEDULE = {
    "compiled": (1 << 20, 1 << 22, DEFAULT_TABLE_BUDGET, 1 << 26, 1 << 28),
    "python": (1 << 20, 1 << 23, DEFAULT_TABLE_BUDGET << 2),
}
"""Heuristic table budgets tried in turn (work units, see `ClairvoyantBound`), per engine.

The compiled search expands states so fast that a bound over more partial worlds costs more
per state (a lookup in each world, memory-bound) than it saves in states: on the hardest
suite instances and on 8 targets x 14 edges it stops paying beyond 2**24 work units. With 15
targets one partial world alone takes 2**23 units, so 2**24 conditions on a single edge and
bounds half the policy; there the 2**26 and 2**28 levels (three and five edges, 0.3 and 1.3 s
to build) are what bring an anytime answer within a few per cent. The tables of 2**28 units
take about 270 MB.

Past 2**24 the edges are chosen for the bound at the root (`CHOICE_SHARE`), not ranked by
impact: at 15 x 20 that takes seeds 0 and 3 from 6.1 and 7.5 % to 2.0 % and exact. Below it
the choice is not made: a first level already strong at the root makes the next one look
no stronger there, the schedule turns it down, and the suite's slowest instances took twice
as long."""
TABLE_BYTES = 1 << 29
"""The most memory a stronger level's tables may take (512 MiB): a problem with few targets
and many edges conditions on so many worlds that its largest levels would take gigabytes."""
SEARCH_SHARE = 0.75
"""Of a time limit, the search's share; the rest is for writing the policy tree out."""
BUILD_MARGIN = 3.0
"""A stronger bound is built only when the time left exceeds this many times its estimate."""
WORK_UNITS_PER_EXPANSION = 12000
"""What one compiled expansion costs in table-building work units (about 10 us against
0.8 ns): the compiled search at one level expands about as many states as the next level's
tables would cost to build, before it builds them."""
STRONGER_GAIN = 0.03
"""A stronger bound replaces a running search when its value at the root exceeds the
running search's bound at the root by this share for every two more edges it conditions
on. Two more edges are four times the partial worlds and cost several times as much per
state; on the planner benchmark's hardest instances a few per cent more at the root is
what it took to save that many states (a bound that hardly moves the root hardly prunes
below it either)."""
TURNED_DOWN_PATIENCE = 32
"""A stronger bound turned down takes over anyway once the running search has searched this
many times as long as when it was turned down: the root is a weak predictor, and on a
hard instance the stronger bound is what ends the search (10 targets x 16 edges, seed 1:
13 s with the weak bound, 0.7 s with the strong one)."""
SECONDS_PER_WORK_UNIT = {"compiled": 3e-9, "python": 2e-8}
"""Rough cost of building tables, to decide when a stronger heuristic pays for itself (the
compiled core builds the Held-Karp tables in C++, the Python engine in NumPy)."""


def _search(
    problem: Problem, root: State, params: SolverParameters, deadline: float | None
) -> tuple[AOStar | CompiledAOStar, bool]:
    """Run PCCTP-AO*, strengthening the heuristic while the search runs long.

    A weak bound is cheap to build but lets the search wander; a strong one costs more to
    build and more per state (a lookup in each of its partial worlds). Each level searches
    for about as long as the next level's tables would take to build. Then the next level
    is built, and it replaces the search only if its bound at the root beats the running
    search's own bound there by `STRONGER_GAIN` per two more edges; otherwise the search
    goes on, the level after is weighed at the next checkpoint, and the level turned down
    takes over anyway after `TURNED_DOWN_PATIENCE` times the search it was weighed at. The
    work thrown away is at most a constant factor of the final search.
    """
    compiled = params.engine != "python" and not unavailable_reason(problem)
    engine = "compiled" if compiled else "python"
    budgets = BUDGET_SCHEDULE[engine] if params.table_budget is None else (params.table_budget,)
    # Only levels that condition on more edges than the one before are worth building, and
    # only those whose tables fit in memory.
    counts = [ClairvoyantBound.conditioned_count(problem, b) for b in budgets]
    levels = [
        i
        for i, c in enumerate(counts)
        if i == 0
        or (c > counts[i - 1] and ClairvoyantBound.table_bytes(problem, budgets[i]) <= TABLE_BYTES)
    ]
    total = SearchStats(engine=engine)
    # Seconds per work unit, as measured on this instance's own tables (at least the prior).
    rate = SECONDS_PER_WORK_UNIT[engine]

    impact = ClairvoyantBound.edge_impact(problem)  # the same at every level

    def work(level_index: int) -> int:
        """The table work of `levels[level_index]`: what its budget buys on this problem."""
        return ClairvoyantBound.work_units(problem, budgets[levels[level_index]])

    def fits(level_index: int) -> bool:
        """Whether the tables of `levels[level_index]` can be built before the deadline."""
        estimate = BUILD_MARGIN * work(level_index) * rate
        return deadline is None or deadline - time.perf_counter() > estimate

    def start(level_index: int) -> AOStar | CompiledAOStar:
        nonlocal rate
        building = time.perf_counter()
        budget = budgets[levels[level_index]]
        # Edges chosen for the root only where tables are dear (see `BUDGET_SCHEDULE`).
        share = CHOICE_SHARE if budget > DEFAULT_TABLE_BUDGET else 0.0
        bound = ClairvoyantBound(problem, table_budget=budget, impact=impact, choice_share=share)
        rate = max(rate, (time.perf_counter() - building) / work(level_index))
        return CompiledAOStar(problem, root, bound) if compiled else AOStar(problem, root, bound)

    def retire(done: AOStar | CompiledAOStar) -> None:
        total.nodes += done.stats.nodes
        total.expanded += done.stats.expanded
        total.seconds += done.stats.seconds

    def effort(running: AOStar | CompiledAOStar) -> float:
        """How long a search has run: expansions for the compiled core, so that a solve does
        the same on a busy machine as on an idle one; seconds for the Python one."""
        return running.stats.expanded if compiled else running.stats.seconds

    def patience(level_index: int) -> float:
        """How much longer to search before weighing this level: about its build time."""
        stronger = work(level_index)
        return max(1, stronger // WORK_UNITS_PER_EXPANSION) if compiled else stronger * rate

    search, used = start(0), 0
    at_root = search.lower_bound  # the running search's bound at the root, before it searched
    candidate = 1  # the next level to weigh
    weigh_at = patience(1) if len(levels) > 1 else math.inf
    turned_down: tuple[AOStar | CompiledAOStar, int, float] | None = None
    """A stronger search not taken, its level, and the effort after which it is anyway."""
    while True:
        if candidate < len(levels) and not fits(candidate):
            candidate, weigh_at = len(levels), math.inf  # no time left to build it
        checkpoint = min(weigh_at, math.inf if turned_down is None else turned_down[2])
        left = None if params.max_expansions is None else params.max_expansions - total.expanded
        limit, expansions = deadline, None if left is None else max(0, left)
        if checkpoint < math.inf:
            if compiled:
                stop = int(checkpoint)
                expansions = stop if expansions is None else min(expansions, stop)
            else:
                stop_s = time.perf_counter() + checkpoint - effort(search)
                limit = stop_s if deadline is None else min(deadline, stop_s)
        exact = search.run(deadline=limit, max_expansions=expansions)
        out_of_budget = (deadline is not None and time.perf_counter() >= deadline) or (
            left is not None and search.stats.expanded >= left
        )
        if exact or out_of_budget or checkpoint == math.inf:
            break
        if turned_down is not None and effort(search) >= turned_down[2]:
            # The weaker bound has searched long after all: the stronger one takes over.
            retire(search)
            search, used, _ = turned_down
            at_root, turned_down = search.lower_bound, None
            weigh_at = patience(candidate) if candidate < len(levels) else math.inf
            continue
        if effort(search) < weigh_at:
            continue
        challenger = start(candidate)
        more_edges = len(challenger.bound.conditioned) - len(search.bound.conditioned)
        if challenger.lower_bound > at_root * (1 + STRONGER_GAIN * more_edges / 2):
            retire(search)
            search, used, at_root, turned_down = challenger, candidate, challenger.lower_bound, None
        else:
            turned_down = (challenger, candidate, TURNED_DOWN_PATIENCE * effort(search))
        candidate += 1
        weigh_at = effort(search) + patience(candidate) if candidate < len(levels) else math.inf
    retire(search)
    total.restarts = used
    total.conditioned_edges = len(search.bound.conditioned)
    search.stats = total
    return search, exact


def solve(
    instance: Instance | Mapping[str, Any],
    *,
    time_limit_s: float | None = None,
    start_state: StartState | Mapping[str, Any] | None = None,
    parameters: SolverParameters | Mapping[str, Any] | None = None,
    blocking: BlockingModel | None = None,
) -> SolveResult:
    """Solve a PCCTP instance exactly with PCCTP-AO*.

    On a time or expansion limit the result is `APPROXIMATE`: the best complete policy found
    (the search's choices where it looked, the optimistic-TSP rule elsewhere) with the search's
    lower bound. Bad input yields `INVALID_INPUT` with a message naming the field.
    """
    began = time.perf_counter()
    try:
        if not isinstance(instance, Instance):
            instance = Instance.parse(instance)
        params = SolverParameters.model_validate(parameters or {})
        if time_limit_s is not None:
            params = params.model_copy(update={"time_limit_s": time_limit_s})
        start = None if start_state is None else StartState.model_validate(start_state)
        extra = [] if start is None else [start.current]
        problem = Problem(
            instance,
            extra_positions=[e for e in extra if e in {n.id for n in instance.nodes}],
            blocking=blocking,
        )
        root = _root_state(problem, start)
    except (InstanceError, StartStateError) as exc:
        return SolveResult(SolveStatus.INVALID_INPUT, str(exc), seconds=time.perf_counter() - began)
    except ValidationError as exc:  # the parameters or the start state
        what = "start state" if "StartState" in exc.title else "solver parameters"
        return SolveResult(
            SolveStatus.INVALID_INPUT,
            format_validation_error(exc, what),
            seconds=time.perf_counter() - began,
        )

    if params.engine == "compiled" and params.budget_m is not None:
        return SolveResult(
            SolveStatus.INVALID_INPUT,
            "parameters.engine: the compiled core has no travel budget; use engine 'auto' or "
            "'python' with budget_m",
            seconds=time.perf_counter() - began,
        )
    if params.engine == "compiled" and unavailable_reason(problem):
        return SolveResult(
            SolveStatus.INVALID_INPUT,
            f"parameters.engine: {unavailable_reason(problem)}; use engine 'auto' or 'python'",
            seconds=time.perf_counter() - began,
        )
    dropped = list(problem.dropped_targets)
    home = problem.pos_of[problem.start]
    if not np.isfinite(problem.known(root.open).pos_dist[root.pos, home]):
        return SolveResult(
            SolveStatus.INFEASIBLE,
            f"node {problem.ids[problem.positions[root.pos]]!r} has no known way back to the start",
            dropped_targets=dropped,
            seconds=time.perf_counter() - began,
        )

    search, exact, tree, cost = _best_policy(problem, root, params, began)
    policy_doc = {"expected_cost": cost, "root": tree}
    policy = Policy.model_validate(policy_doc)
    statistics = policy_statistics(instance, policy)
    if params.budget_m is not None:
        longest = max(b.cost for b in statistics.branches)
        if not (exact and longest <= params.budget_m):
            guide = search.choose(tsp_rule(problem))
            return _solve_within_budget(instance, problem, root, params, began, guide)
        # The unconstrained optimum fits in the budget: it is the budget's optimum too.
    lower = cost if exact else min(search.lower_bound, cost)
    message = ""
    if dropped:
        message = f"dropped targets no world can reach: {dropped}"
    status = SolveStatus.EXACT if exact else SolveStatus.APPROXIMATE
    if not exact:
        message = (message + "; " if message else "") + "search budget ran out before optimality"
    budgeted: dict[str, Any] = {}
    if params.budget_m is not None:
        message = (message + "; " if message else "") + (
            f"every branch within {params.budget_m:g} m (the longest {longest:.0f} m): the "
            "unconstrained optimum fits"
        )
        reachable = expected_reachable(problem)
        budgeted = {
            "budget_m": params.budget_m,
            "expected_visited": reachable,
            "coverage": None if reachable is None else 1.0,
            "longest_branch_m": longest,
        }
    return SolveResult(
        status=status,
        message=message,
        policy=policy_doc,
        expected_cost=cost,
        lower_bound=lower,
        statistics=statistics,
        dropped_targets=dropped,
        search=search.stats,
        seconds=time.perf_counter() - began,
        **budgeted,
    )


def _solve_within_budget(
    instance: Instance,
    problem: Problem,
    root: State,
    params: SolverParameters,
    began: float,
    guide: Callable[[State], Action] | None = None,
) -> SolveResult:
    """`solve` with `parameters.budget_m`: the budgeted search (`shared.planning.budget`)."""
    assert params.budget_m is not None
    budget = params.budget_m
    limit = params.time_limit_s
    found = budget_policy(
        problem,
        root,
        budget,
        deadline=None if limit is None else began + SEARCH_SHARE * limit,
        max_states=params.max_expansions or DEFAULT_MAX_STATES,
        guide=guide,
    )
    dropped = list(problem.dropped_targets)
    if found is None:
        home = float(problem.known(root.open).pos_dist[root.pos, problem.pos_of[problem.start]])
        return SolveResult(
            SolveStatus.INFEASIBLE,
            f"parameters.budget_m: {budget:g} m is less than the way home ({home:.0f} m); "
            "raise the budget",
            dropped_targets=dropped,
            seconds=time.perf_counter() - began,
            budget_m=budget,
        )
    coverage = found.coverage
    parts = [f"every branch within {budget:g} m (the longest {found.longest_branch_m:.0f} m)"]
    if coverage is not None and coverage < 1 - 1e-9:
        parts.append(f"visits {100 * coverage:.1f} % of the reachable targets in expectation")
    if not found.exact:
        parts.append(
            f"search stopped after {found.states} states: the unconstrained plan where the "
            "budget allows it, a greedy rule elsewhere"
        )
    if dropped:
        parts.append(f"dropped targets no world can reach: {dropped}")
    policy = Policy.model_validate(found.policy)
    return SolveResult(
        status=SolveStatus.EXACT if found.exact else SolveStatus.APPROXIMATE,
        message="; ".join(parts),
        policy=found.policy,
        expected_cost=found.expected_cost,
        lower_bound=found.expected_cost if found.exact else None,
        statistics=policy_statistics(instance, policy),
        dropped_targets=dropped,
        search=SearchStats(nodes=found.states, expanded=found.states, engine="budget"),
        seconds=time.perf_counter() - began,
        budget_m=budget,
        expected_visited=found.expected_visited,
        coverage=coverage,
        longest_branch_m=found.longest_branch_m,
    )


def _best_policy(
    problem: Problem, root: State, params: SolverParameters, began: float
) -> tuple[AOStar | CompiledAOStar, bool, dict[str, Any], float]:
    """Search, then write the policy out: (the search, whether it is exact, the policy tree,
    its expected cost).

    The search stops early enough to leave time for writing the policy out, so the whole
    solve keeps within its limit; when it is not exact, the optimistic-TSP rule's policy is
    built too while time remains, and the cheaper one kept."""
    limit = params.time_limit_s
    deadline = None if limit is None else began + limit
    search_deadline = None if limit is None else began + SEARCH_SHARE * limit
    search, exact = _search(problem, root, params, search_deadline)
    fallback = tsp_rule(problem)
    tree, cost = TreeBuilder(problem, search.choose(fallback)).build(root)
    if not exact:
        with contextlib.suppress(TreeTimeout):
            alt_tree, alt_cost = TreeBuilder(problem, fallback, deadline).build(root)
            if alt_cost < cost:
                tree, cost = alt_tree, alt_cost
    return search, exact, tree, cost
