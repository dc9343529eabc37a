"""Every shared reference case: optimal and privileged costs, policy walks in every world."""

from __future__ import annotations

import pytest

from shared.planning.baselines import privileged_expected_cost
from shared.planning.dp import exhaustive_expected_cost
from shared.planning.instance import Instance
from shared.planning.model import State
from shared.planning.policy import Policy, world_outcomes
from shared.planning.problem import Problem
from shared.planning.solve import SolveStatus, solve
from tests.fixtures.instances import reference_cases

CASES = reference_cases()
IDS = [name for name, _ in CASES]


@pytest.mark.parametrize(("name", "case"), CASES, ids=IDS)
def test_pcctp_aostar_is_optimal(name, case):
    result = solve(case)
    reference = case["reference"]["optimal_expected_cost"]
    assert result.status is SolveStatus.EXACT
    assert result.expected_cost == pytest.approx(reference, rel=1e-6)
    assert result.lower_bound == pytest.approx(reference, rel=1e-6)
    assert result.gap == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize(("name", "case"), CASES, ids=IDS)
def test_policy_walks_legally_in_every_world_at_its_stated_cost(name, case):
    instance = Instance.parse(case)
    result = solve(instance)
    assert result.policy is not None
    policy = Policy.model_validate(result.policy)
    outcomes = list(world_outcomes(instance, policy))
    assert len(outcomes) == 2 ** len(instance.stochastic_edges)
    assert sum(o.probability for o in outcomes) == pytest.approx(1.0)
    walked = sum(o.probability * o.cost for o in outcomes)
    assert walked == pytest.approx(policy.expected_cost, rel=1e-9)


@pytest.mark.parametrize(("name", "case"), CASES, ids=IDS)
def test_exhaustive_dp_matches_reference(name, case):
    value = exhaustive_expected_cost(Instance.parse(case))
    assert value == pytest.approx(case["reference"]["optimal_expected_cost"], rel=1e-6)


@pytest.mark.parametrize(("name", "case"), CASES, ids=IDS)
def test_privileged_matches_reference(name, case):
    problem = Problem(Instance.parse(case))
    value = privileged_expected_cost(problem, State(problem.pos_of[problem.start], 0, 0, 0))
    assert value == pytest.approx(case["reference"]["privileged_expected_cost"], rel=1e-6)
