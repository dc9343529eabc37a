"""PCCTP under a travel budget: exact against the exhaustive DP when the budget is loose,
every branch within it when it is tight, and the most targets it allows."""

from __future__ import annotations

import math
import re

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shared.planning.budget import budget_policy
from shared.planning.dp import exhaustive_expected_cost
from shared.planning.instance import Instance
from shared.planning.model import State
from shared.planning.policy import Policy, branches, world_outcomes
from shared.planning.problem import Problem
from shared.planning.solve import SolveStatus, solve
from tests.fixtures.instances import small_instances, small_lake

PROPERTY = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SMALL = small_instances(max_nodes=6, max_stochastic=3, max_targets=3)


def _root(problem: Problem) -> State:
    return State(problem.pos_of[problem.start], 0, 0, 0)


@PROPERTY
@given(SMALL)
def test_a_loose_budget_gives_the_pcctp_optimum_of_the_exhaustive_dp(instance):
    """The budgeted search itself (not the shortcut to the unconstrained solver)."""
    problem = Problem(instance)
    found = budget_policy(problem, _root(problem), 1e9)
    assert found is not None and found.exact
    assert found.expected_cost == pytest.approx(exhaustive_expected_cost(instance), abs=1e-6)
    assert found.expected_reachable is not None
    assert found.expected_visited == pytest.approx(found.expected_reachable, abs=1e-9)


@PROPERTY
@given(SMALL, st.floats(0.05, 1.0))
def test_every_branch_keeps_within_a_tight_budget_and_more_budget_never_covers_less(
    instance, fraction
):
    problem = Problem(instance)
    loose = budget_policy(problem, _root(problem), 1e9)
    assert loose is not None
    budget = max(fraction * loose.longest_branch_m, 1e-3)
    tight = budget_policy(problem, _root(problem), budget)
    assert tight is not None and tight.exact
    walked = branches(instance, Policy.model_validate(tight.policy))
    assert max(b.cost for b in walked) <= budget + 1e-6
    assert tight.expected_cost == pytest.approx(sum(b.probability * b.cost for b in walked))
    # Walked in every world, each step legal (the world walker, not the search's own sums).
    worlds = list(world_outcomes(instance, Policy.model_validate(tight.policy), budget_m=budget))
    assert tight.expected_cost == pytest.approx(sum(w.probability * w.cost for w in worlds))
    assert tight.expected_visited <= loose.expected_visited + 1e-9
    half = budget_policy(problem, _root(problem), budget / 2)
    assert half is not None and half.expected_visited <= tight.expected_visited + 1e-9


def _line(costs: dict[tuple[int, int], float], p_block: float | None = None) -> Instance:
    edges = [{"u": u, "v": v, "cost": c} for (u, v), c in costs.items()]
    if p_block is not None:
        edges[0]["p_block"] = p_block
    return Instance.parse(
        {
            "nodes": [{"id": i} for i in range(3)],
            "edges": edges,
            "start": 0,
            "targets": [1, 2],
        }
    )


def test_a_budget_that_cannot_reach_every_target_takes_the_most_it_can():
    lake = _line({(0, 1): 10.0, (0, 2): 100.0})
    short = solve(lake, parameters={"budget_m": 50})
    assert short.status is SolveStatus.EXACT
    assert short.expected_cost == 20.0 and short.coverage == 0.5
    assert short.policy == {"expected_cost": 20.0, "root": {"path": [0, 1, 0]}}
    assert "visits 50.0 % of the reachable targets" in short.message
    enough = solve(lake, parameters={"budget_m": 220})
    assert enough.expected_cost == 220.0 and enough.coverage == 1.0


def test_an_attempt_is_only_made_when_both_outcomes_leave_a_way_home():
    """Target 1 lies across a passage (10 m open, 40 m to find it blocked) or round by 2
    (2 x 40 m there and back). Unconstrained, the boat tries the passage (70 m expected
    against 80 m). With 80 m it may not: found blocked, it would have 40 m behind it and
    80 m round to go. It sails round."""
    lake = Instance.parse(
        {
            "nodes": [{"id": i} for i in range(3)],
            "edges": [
                {"u": 0, "v": 1, "cost": 10.0, "p_block": 0.5, "blocked_cost": 40.0},
                {"u": 0, "v": 2, "cost": 20.0},
                {"u": 2, "v": 1, "cost": 20.0},
            ],
            "start": 0,
            "targets": [1],
        }
    )
    free = solve(lake)
    assert free.policy is not None and free.policy["root"]["attempt"] == [0, 1]
    assert free.expected_cost == 70.0
    tight = solve(lake, parameters={"budget_m": 80})
    assert tight.policy == {"expected_cost": 80.0, "root": {"path": [0, 2, 1, 2, 0]}}
    assert tight.coverage == 1.0 and tight.longest_branch_m == 80.0


def test_budget_mistakes_are_named():
    lake = small_lake(0.25)
    home = solve(lake, parameters={"budget_m": 10}, start_state={"current": 4, "visited": [1, 4]})
    assert home.status is SolveStatus.INFEASIBLE
    assert home.message.startswith("parameters.budget_m: 10 m is less than the way home")
    compiled = solve(lake, parameters={"budget_m": 1000, "engine": "compiled"})
    assert compiled.status is SolveStatus.INVALID_INPUT and "budget" in compiled.message
    negative = solve(lake, parameters={"budget_m": -5})
    assert negative.status is SolveStatus.INVALID_INPUT and "budget_m" in negative.message


def test_the_small_lake_under_its_own_longest_branch_is_the_unconstrained_optimum():
    lake = small_lake(0.25)
    free = solve(lake)
    assert free.statistics is not None
    longest = max(b.cost for b in free.statistics.branches)
    fits = solve(lake, parameters={"budget_m": longest})
    assert fits.status is SolveStatus.EXACT and fits.expected_cost == free.expected_cost
    tighter = solve(lake, parameters={"budget_m": 0.9 * longest})
    assert tighter.status is SolveStatus.EXACT and tighter.longest_branch_m is not None
    assert tighter.longest_branch_m <= 0.9 * longest and tighter.coverage is not None
    assert 0.9 < tighter.coverage < 1.0 and not math.isclose(
        tighter.expected_cost or 0, free.expected_cost or 0
    )
    summary = tighter.summary()
    assert summary["budget_m"] == 0.9 * longest and summary["coverage"] == tighter.coverage


def test_a_search_cut_short_says_so_and_still_keeps_every_branch_within_the_budget():
    lake = small_lake(0.25)
    free = solve(lake)
    assert free.statistics is not None
    budget = 0.9 * max(b.cost for b in free.statistics.branches)
    cut = solve(lake, parameters={"budget_m": budget, "max_expansions": 50})
    assert cut.status is SolveStatus.APPROXIMATE
    assert re.search(r"search stopped after 5\d states: the unconstrained plan", cut.message)
    assert cut.policy is not None and cut.statistics is not None
    assert max(b.cost for b in cut.statistics.branches) <= budget + 1e-6
    # The unconstrained plan, followed where the budget allows, covers as much as the exact
    # answer on this lake (97.8 %), where the greedy rule alone visits less.
    exact = solve(lake, parameters={"budget_m": budget})
    assert cut.coverage is not None and exact.coverage is not None
    assert cut.coverage == pytest.approx(exact.coverage, abs=0.05)
