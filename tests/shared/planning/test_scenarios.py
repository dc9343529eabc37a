"""Correlated blocking: scenarios that edges share, planned for exactly.

The search, the exhaustive DP and the world walker all condition on what has been observed;
they must agree with each other, and a scenario-free model must give the old answers.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from shared.errors import InstanceError
from shared.planning.aostar import AOStar
from shared.planning.blocking import IndependentBlocking, ScenarioBlocking, blocking_model
from shared.planning.dp import ExhaustiveDP
from shared.planning.heuristic import ClairvoyantBound
from shared.planning.instance import Instance
from shared.planning.model import State
from shared.planning.policy import Policy, world_outcomes
from shared.planning.problem import Problem, bits
from shared.planning.solve import SolveStatus, solve
from tests.fixtures.instances import scenario_instances, two_straits

PROPERTY = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SIZES = {"max_nodes": 7, "max_stochastic": 4, "max_targets": 4}


def walked_cost(instance: Instance, tree: dict, blocking=None) -> float:
    policy = Policy.model_validate({"expected_cost": 0, "root": tree})
    return sum(o.probability * o.cost for o in world_outcomes(instance, policy, blocking=blocking))


@PROPERTY
@given(scenario_instances(**SIZES))
def test_the_mixture_is_solved_exactly_and_walks_at_its_cost(instance):
    result = solve(instance)
    assert result.status is SolveStatus.EXACT
    assert result.search.engine == "python"  # the compiled core is independent-only
    optimum = ExhaustiveDP(instance).value()
    assert result.expected_cost == pytest.approx(optimum, rel=1e-9, abs=1e-9)
    assert result.policy is not None
    assert walked_cost(instance, result.policy["root"]) == pytest.approx(
        result.expected_cost, rel=1e-9, abs=1e-9
    )


@PROPERTY
@given(scenario_instances(**SIZES))
def test_the_bound_stays_admissible_under_the_mixture(instance):
    problem = Problem(instance)
    root = State(problem.pos_of[problem.start], 0, 0, 0)
    dp = ExhaustiveDP(instance)
    # Budgets that condition on no edge, on one or two (the others unconditioned), on all.
    for budget in (1, 200, 700, 1 << 24):
        search = AOStar(problem, root, ClairvoyantBound(problem, table_budget=budget))
        search.run()
        for state, node in search.nodes.items():
            known = {}
            for e in bits(state.open):
                known[frozenset(problem.edge_label(e))] = True
            for e in bits(state.blocked):
                known[frozenset(problem.edge_label(e))] = False
            truth = dp.value(
                problem.ids[problem.positions[state.pos]],
                [problem.ids[problem.targets[i]] for i in bits(state.visited)],
                known,
            )
            assert node.h <= truth + 1e-9 * max(1.0, truth), (state, node.h, truth)


@PROPERTY
@given(scenario_instances(**SIZES))
def test_world_probabilities_are_the_mixtures_conditioned_on_what_is_known(instance):
    model = blocking_model(instance)
    assert isinstance(model, ScenarioBlocking)
    k = len(instance.stochastic_edges)
    edges = np.arange(k, dtype=np.int64)
    worlds, probs = model.world_distribution(edges, 0, 0)
    assert probs.sum() == pytest.approx(1.0)
    for e in range(k):
        # The marginal of each edge, and the posterior after seeing it blocked.
        blocked = sum(p for w, p in zip(worlds, probs, strict=True) if not w >> e & 1)
        assert blocked == pytest.approx(model.p_blocked(e, 0, 0))
        assert model.p_blocked(e, 0, 0) == pytest.approx(model.marginal[e])
        for f in range(k):
            if f == e:
                continue
            both = sum(
                p for w, p in zip(worlds, probs, strict=True) if not w >> e & 1 and not w >> f & 1
            )
            assert model.p_blocked(f, 0, 1 << e) == pytest.approx(both / blocked)


def test_one_scenario_is_the_independent_model():
    instance = _straits()
    single = Instance.parse(
        {
            **instance.model_dump(mode="json", exclude_none=True),
            "scenarios": [{"name": "only", "weight": 1.0}],
        }
    )
    independent = solve(instance.model_copy(update={"scenarios": None}))
    assert solve(single).expected_cost == pytest.approx(independent.expected_cost, rel=1e-12)


def _straits() -> Instance:
    return Instance.parse(two_straits())


def test_where_straits_dry_together_the_plan_changes_and_costs_less_under_the_truth():
    """Independent edges say: one strait dry, still try the other (half the time open).
    The scenarios say: it is likely low water, so go round. Both plans are judged by the
    scenarios, the true model here."""
    truth = _straits()
    correlated = solve(truth)
    independent = solve(truth.model_copy(update={"scenarios": None}))
    assert correlated.policy is not None and independent.policy is not None
    first = correlated.policy["root"]
    assert "attempt" not in first["if_blocked"]  # goes round to the other target
    assert "attempt" in independent.policy["root"]["if_blocked"]  # tries the other strait
    under_truth = walked_cost(truth, independent.policy["root"])
    assert correlated.expected_cost is not None
    assert correlated.expected_cost == pytest.approx(walked_cost(truth, first))
    assert correlated.expected_cost < 0.95 * under_truth


def test_bad_scenarios_are_refused_naming_the_field_and_the_fix():
    document = _straits().model_dump(mode="json", exclude_none=True)
    document["scenarios"][0]["weight"] = 0.9
    document["scenarios"][1]["p_block"].append({"u": 0, "v": 3, "p_block": 0.5})
    with pytest.raises(InstanceError) as caught:
        Instance.parse(document)
    message = str(caught.value)
    assert "weights sum to 1.4" in message and "make them sum to 1" in message
    assert "scenarios[1].p_block[2]" in message and "deterministic" in message
    document = _straits().model_dump(mode="json", exclude_none=True)
    document["scenarios"][0]["p_block"][0]["p_block"] = 1.0
    with pytest.raises(InstanceError, match=r"scenarios\[0\]\.p_block\[0\]\.p_block"):
        Instance.parse(document)


def test_independent_readers_still_read_a_scenario_instance():
    """The block is an added key: the same document minus it is an ordinary instance."""
    instance = _straits()
    text = instance.to_json()
    assert '"scenarios"' in text
    plain = Instance.parse(
        {k: v for k, v in instance.model_dump(mode="json").items() if k != "scenarios"}
    )
    assert isinstance(blocking_model(plain), IndependentBlocking)
    assert solve(plain).status is SolveStatus.EXACT


def test_the_bound_weighs_its_partial_worlds_by_everything_observed():
    """Conditioned on strait 0-1 alone, the bound's two partial worlds must follow what was
    seen of strait 0-2 too: after 0-2 is found dry, low water is likely and so is 0-1 dry."""
    problem = Problem(_straits())
    per_world = (1 << problem.T) * (problem.T + 1) * problem.T
    bound = ClairvoyantBound(problem, table_budget=2 * per_world)
    assert len(bound.conditioned) == 1
    seen = 1 - int(bound.conditioned[0])  # the other strait's bit
    blocked_after = bound._bundle(0, 1 << seen)
    p_dry = dict(zip(blocked_after.worlds.tolist(), blocked_after.probs.tolist(), strict=True))
    total = sum(p_dry.values())
    assert p_dry[0] / total == pytest.approx(0.905)  # world 0: the conditioned strait dry
    open_after = bound._bundle(1 << seen, 0)
    p_open = dict(zip(open_after.worlds.tolist(), open_after.probs.tolist(), strict=True))
    assert p_open[0] / sum(p_open.values()) == pytest.approx(0.095)


def test_water_level_scenarios_keep_each_edge_marginal_and_order_the_levels():
    from shared.planning.generator import generate_instance, water_level_scenarios

    plain = generate_instance(4, 5, 4)
    wet = water_level_scenarios(plain)
    model = blocking_model(wet)
    assert isinstance(model, ScenarioBlocking)
    assert model.names == ("low water", "normal water", "high water")
    assert np.all(model.p_block[0] >= model.p_block[1])
    assert np.all(model.p_block[1] >= model.p_block[2])
    stated = np.array([e.p_block for e in wet.stochastic_edges])
    assert stated == pytest.approx(model.marginal)
    assert solve(wet).status is SolveStatus.EXACT


def test_compare_judges_the_independent_planner_under_the_scenarios():
    from shared.planning.evaluate import INDEPENDENT, compare

    truth = _straits()
    result = compare(truth)
    independent = result.methods[INDEPENDENT]
    assert independent.expected_cost == pytest.approx(180.0)
    assert result.methods["pcctp"].expected_cost == pytest.approx(166.65)
    assert independent.expected_regret > result.methods["pcctp"].expected_regret


def test_branch_odds_and_statistics_follow_the_scenarios():
    """Each leaf's probability is conditioned on the outcomes before it, so the statistics'
    expected cost is the solve's, not the independent model's."""
    from shared.planning.policy import branches, policy_statistics

    truth = _straits()
    result = solve(truth)
    assert result.policy is not None
    policy = Policy.model_validate(result.policy)
    probabilities = sorted(round(b.probability, 4) for b in branches(truth, policy))
    assert probabilities == [0.0475, 0.4525, 0.5]
    assert policy_statistics(truth, policy).expected_cost == pytest.approx(166.65)
