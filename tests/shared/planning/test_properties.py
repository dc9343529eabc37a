"""Properties on random small lakes, checked against exhaustive DP and the world walker."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shared.errors import PolicyError
from shared.planning.aostar import AOStar
from shared.planning.baselines import BASELINES, privileged_expected_cost
from shared.planning.dp import ExhaustiveDP
from shared.planning.heuristic import ClairvoyantBound
from shared.planning.instance import Instance
from shared.planning.model import State, TreeBuilder
from shared.planning.policy import Decision, Policy, branch_outcomes, world_outcomes
from shared.planning.problem import Problem, bits
from shared.planning.solve import SolveStatus, solve
from tests.fixtures.instances import small_instances

PROPERTY = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def walked_cost(instance: Instance, tree: dict) -> float:
    policy = Policy.model_validate({"expected_cost": 0, "root": tree})
    return sum(o.probability * o.cost for o in world_outcomes(instance, policy))


@PROPERTY
@given(small_instances())
def test_solver_is_optimal_and_its_cost_is_what_the_walk_costs(instance):
    result = solve(instance)
    assert result.status is SolveStatus.EXACT
    optimum = ExhaustiveDP(instance).value()
    assert result.expected_cost == pytest.approx(optimum, rel=1e-9, abs=1e-9)
    assert result.policy is not None
    assert walked_cost(instance, result.policy["root"]) == pytest.approx(
        result.expected_cost, rel=1e-9, abs=1e-9
    )


def _as_start(problem: Problem, state: State) -> dict:
    known = {}
    for e in bits(state.open):
        known[frozenset(problem.edge_label(e))] = True
    for e in bits(state.blocked):
        known[frozenset(problem.edge_label(e))] = False
    return {
        "current": problem.ids[problem.positions[state.pos]],
        "visited": [problem.ids[problem.targets[i]] for i in bits(state.visited)],
        "known": known,
    }


@PROPERTY
@given(small_instances())
def test_heuristic_never_exceeds_the_true_cost_to_go(instance):
    problem = Problem(instance)
    root = State(problem.pos_of[problem.start], 0, 0, 0)
    # A tiny table budget forces partial worlds, the looser (still admissible) regime; one
    # edge of several, chosen for the root rather than by impact, must be admissible too.
    one_edge = 2 * (1 << problem.T) * (problem.T + 1) * max(1, problem.T)
    for budget, share in ((1, 0.0), (one_edge, math.inf), (1 << 24, 0.0)):
        bound = ClairvoyantBound(problem, table_budget=budget, choice_share=share)
        search = AOStar(problem, root, bound)
        search.run()
        dp = ExhaustiveDP(instance)
        for state, node in search.nodes.items():
            s = _as_start(problem, state)
            truth = dp.value(s["current"], s["visited"], s["known"])
            assert node.h <= truth + 1e-9 * max(1.0, truth), (state, node.h, truth)


@PROPERTY
@given(small_instances())
def test_privileged_le_optimal_le_every_baseline(instance):
    problem = Problem(instance)
    root = State(problem.pos_of[problem.start], 0, 0, 0)
    privileged = privileged_expected_cost(problem, root)
    result = solve(instance)
    assert result.expected_cost is not None
    assert privileged <= result.expected_cost + 1e-9
    for name, factory in BASELINES.items():
        tree, cost = TreeBuilder(problem, factory(problem, root)).build(root)
        assert result.expected_cost <= cost + 1e-9, name
        assert walked_cost(instance, tree) == pytest.approx(cost, rel=1e-9, abs=1e-9), name


@PROPERTY
@given(small_instances(), st.randoms(use_true_random=False))
def test_replanning_mid_mission_agrees_with_the_subtree(instance, rng):
    result = solve(instance)
    assert result.policy is not None
    node = Decision.model_validate(result.policy["root"])
    targets = set(instance.targets)
    p_block = {frozenset((e.u, e.v)): e for e in instance.edges}
    visited: set = set()
    states: list[dict] = []
    # Walk down a random branch; replan at the start of the decision we stop at.
    while node.attempt is not None and rng.random() < 0.7:
        visited |= targets & set(node.path)
        u, v = node.attempt
        opened = rng.random() < 0.5
        states.append({"u": u, "v": v, "state": "traversable" if opened else "blocked"})
        nxt = node.if_traversable if opened else node.if_blocked
        assert nxt is not None
        node = nxt
        if opened:
            visited |= targets & {v}
    subtree_cost = _expected(node, p_block)
    replanned = solve(
        instance,
        start_state={
            "current": node.path[0],
            "visited": sorted(visited, key=str),
            "edge_states": states,
        },
    )
    assert replanned.status is SolveStatus.EXACT
    assert replanned.expected_cost == pytest.approx(subtree_cost, rel=1e-9, abs=1e-9)


@PROPERTY
@given(small_instances(), st.sampled_from(["solved", "greedy", "truncated"]))
def test_one_walk_per_branch_says_what_one_walk_per_world_says(instance, which):
    """`branch_outcomes` (what `voyageur plan check` walks) against `world_outcomes`: the
    same expected cost, probabilities summing to one, and a policy that ends a branch early
    refused by both."""
    problem = Problem(instance)
    root = State(problem.pos_of[problem.start], 0, 0, 0)
    if which == "greedy":
        tree, _ = TreeBuilder(problem, BASELINES["greedy"](problem, root)).build(root)
    else:
        result = solve(instance)
        assert result.policy is not None
        tree = result.policy["root"]
    if which == "truncated":  # the first decision goes straight home: targets left unvisited
        tree = {"path": [instance.start], "attempt": None}
    policy = Policy.model_validate({"expected_cost": 0, "root": tree})
    try:
        by_world = sum(o.probability * o.cost for o in world_outcomes(instance, policy))
    except PolicyError as exc:
        with pytest.raises(PolicyError, match=str(exc).split(":")[0]):
            list(branch_outcomes(instance, policy))
        return
    branches = list(branch_outcomes(instance, policy))
    assert sum(b.probability for b in branches) == pytest.approx(1.0, rel=1e-12)
    assert sum(b.probability * b.cost for b in branches) == pytest.approx(by_world, rel=1e-9)


def _expected(node: Decision, edges: dict) -> float:
    cost = sum(edges[frozenset(pair)].cost for pair in itertools.pairwise(node.path))
    if node.attempt is None:
        return cost
    e = edges[frozenset(node.attempt)]
    assert node.if_traversable is not None and node.if_blocked is not None
    return (
        cost
        + (1 - e.p_block) * (e.cost + _expected(node.if_traversable, edges))
        + (e.p_block * (e.attempt_cost_blocked + _expected(node.if_blocked, edges)))
    )
