"""Running out of budget is a status with the best policy so far and its bound, never a hang."""

from __future__ import annotations

import pytest

from shared.planning.dp import exhaustive_expected_cost
from shared.planning.generator import generate_instance
from shared.planning.policy import Policy, world_outcomes
from shared.planning.solve import SolverParameters, SolveStatus, solve

# Needs a few hundred expansions to prove optimality; DP still handles it.
MEDIUM = generate_instance(202313225, 3, 5)


def test_expansion_budget_gives_a_valid_policy_bracketing_the_optimum():
    optimum = exhaustive_expected_cost(MEDIUM)
    result = solve(MEDIUM, parameters={"max_expansions": 3})
    assert result.status is SolveStatus.APPROXIMATE
    assert result.expected_cost is not None and result.lower_bound is not None
    assert result.lower_bound <= optimum + 1e-6 <= result.expected_cost + 2e-6
    assert result.gap is not None and 0 <= result.gap < 1
    assert "budget" in result.message
    policy = Policy.model_validate(result.policy)
    walked = sum(o.probability * o.cost for o in world_outcomes(MEDIUM, policy))
    assert walked == pytest.approx(result.expected_cost, rel=1e-9)


def test_time_limit_is_respected_on_a_hard_instance():
    """This instance takes minutes to solve exactly: stopped at its limit, the solver
    returns the best policy and bound so far. (How closely a limit is kept is measured by
    `voyageur bench planner --time-limit-s`, never asserted in a test.)"""
    hard = generate_instance(0, 15, 20)
    result = solve(hard, time_limit_s=0.5)
    assert result.status is SolveStatus.APPROXIMATE
    assert "search budget ran out" in result.message
    assert result.lower_bound is not None and result.expected_cost is not None
    assert result.lower_bound <= result.expected_cost


def test_parameters_are_declared_and_checked():
    assert SolverParameters.model_validate({"time_limit_s": 2}).time_limit_s == 2
    bad = solve(MEDIUM, parameters={"time_limit_s": -1})
    assert bad.status is SolveStatus.INVALID_INPUT
    assert "time_limit_s" in bad.message
    unknown = solve(MEDIUM, parameters={"speed": "max"})
    assert unknown.status is SolveStatus.INVALID_INPUT
    assert "speed" in unknown.message


def test_enough_budget_is_exact():
    result = solve(MEDIUM, parameters={"max_expansions": 100_000})
    assert result.status is SolveStatus.EXACT
    assert result.expected_cost == pytest.approx(exhaustive_expected_cost(MEDIUM), rel=1e-9)


def test_a_large_lake_gets_the_stronger_bounds_its_time_limit_can_build():
    """15 targets x 20 edges: the first levels' tables condition on no edge at all, and the
    bound they give is half the policy. Building the next levels was judged by the first
    ones' cost per unit of *budget*, which a problem this size uses little of, so none was
    ever built (gap 54 % at 6 s, 47 % at 60 s). Judged by the work they really take, levels
    conditioning on three and more edges fit well inside the limit."""
    result = solve(generate_instance(1, 15, 20), time_limit_s=6)
    assert result.status is SolveStatus.APPROXIMATE
    assert result.search is not None and result.search.conditioned_edges >= 3
    assert result.gap is not None and result.gap < 0.25
