"""The compiled search core against its Python reference and the exhaustive DP.

compiled == Python == DP on random small lakes, the compiled bound equal to `ClairvoyantBound`
on every state the Python search visits, policies walked in every world, and the compiled
tables equal to their NumPy references to the last bit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components

from shared.planning import compiled
from shared.planning.aostar import AOStar
from shared.planning.compiled import CompiledAOStar
from shared.planning.dp import ExhaustiveDP
from shared.planning.generator import generate_instance
from shared.planning.heuristic import CHOICE_SHARE, ClairvoyantBound, _toll_table, insert_edges
from shared.planning.instance import Instance
from shared.planning.model import State
from shared.planning.policy import Policy, world_outcomes
from shared.planning.problem import IndependentBlocking, Problem
from shared.planning.solve import SolveStatus, solve
from shared.planning.tsp import held_karp_table
from tests.fixtures.instances import small_instances

PROPERTY = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def walked_cost(instance: Instance, tree: dict) -> float:
    policy = Policy.model_validate({"expected_cost": 0, "root": tree})
    return sum(o.probability * o.cost for o in world_outcomes(instance, policy))


def test_the_installed_package_has_the_compiled_core():
    """`pip install -e .` builds it; a silent fall-back to Python would hide a broken build."""
    assert compiled.AVAILABLE, compiled.unavailable_reason(Problem(generate_instance(0, 2, 1)))
    assert solve(generate_instance(0, 4, 3)).search.engine == "compiled"


@PROPERTY
@given(small_instances(max_nodes=8, max_stochastic=5, max_targets=5))
def test_compiled_equals_python_equals_dp_and_walks_at_its_cost(instance):
    fast = solve(instance, parameters={"engine": "compiled"})
    slow = solve(instance, parameters={"engine": "python"})
    assert fast.status is slow.status is SolveStatus.EXACT
    assert (fast.search.engine, slow.search.engine) == ("compiled", "python")
    optimum = ExhaustiveDP(instance).value()
    assert fast.expected_cost == pytest.approx(optimum, rel=1e-9, abs=1e-9)
    assert slow.expected_cost == pytest.approx(optimum, rel=1e-9, abs=1e-9)
    assert fast.policy is not None
    assert walked_cost(instance, fast.policy["root"]) == pytest.approx(
        fast.expected_cost, rel=1e-9, abs=1e-9
    )


@PROPERTY
@given(small_instances(max_nodes=8, max_stochastic=5, max_targets=5), st.sampled_from([1, 1 << 24]))
def test_compiled_bound_equals_the_python_bound_on_every_searched_state(instance, budget):
    """Same tables, same lookups: the bound of every state of the Python search graph, and
    the two searches expand the same number of states."""
    problem = Problem(instance)
    root = State(problem.pos_of[problem.start], 0, 0, 0)
    bound = ClairvoyantBound(problem, table_budget=budget)
    python = AOStar(problem, root, bound)
    python.run()
    fast = compiled.CompiledAOStar(problem, root, bound)
    assert fast.run()
    assert fast.lower_bound == pytest.approx(python.lower_bound, rel=1e-9, abs=1e-9)
    assert fast.stats.expanded == python.stats.expanded
    for state, node in python.nodes.items():
        if node.expanded and node.solved and node.f == 0.0:
            continue  # terminal: no bound is asked for
        assert fast.heuristic(state) == pytest.approx(node.h, rel=1e-9, abs=1e-9), state


@pytest.mark.parametrize(("seed", "targets", "edges"), [(3, 8, 8), (7, 10, 6), (2, 6, 10)])
def test_lake_sized_instances_agree_with_the_python_search(seed, targets, edges):
    instance = generate_instance(seed, targets, edges)
    fast = solve(instance, parameters={"engine": "compiled"})
    slow = solve(instance, parameters={"engine": "python"})
    assert fast.status is slow.status is SolveStatus.EXACT
    assert fast.expected_cost == pytest.approx(slow.expected_cost, rel=1e-9)
    assert fast.policy is not None
    assert walked_cost(instance, fast.policy["root"]) == pytest.approx(fast.expected_cost, rel=1e-9)


def test_mid_mission_start_agrees_with_the_python_search():
    instance = generate_instance(5, 6, 5)
    first = solve(instance)
    assert first.policy is not None
    root = first.policy["root"]
    u, v = root["attempt"]
    start = {
        "current": u,
        "visited": [t for t in instance.targets if t in root["path"]],
        "edge_states": [{"u": u, "v": v, "state": "blocked"}],
    }
    fast = solve(instance, start_state=start, parameters={"engine": "compiled"})
    slow = solve(instance, start_state=start, parameters={"engine": "python"})
    assert fast.status is SolveStatus.EXACT
    assert fast.search.engine == "compiled"
    assert fast.expected_cost == pytest.approx(slow.expected_cost, rel=1e-9)


class _Correlated(IndependentBlocking):
    """Any model but the independent one is searched by the Python engine."""


def test_other_blocking_models_fall_back_to_python_and_say_why():
    instance = generate_instance(1, 4, 3)
    model = _Correlated(tuple(e.p_block for e in instance.edges if e.stochastic))
    auto = solve(instance, blocking=model)
    assert auto.status is SolveStatus.EXACT
    assert auto.search.engine == "python"
    forced = solve(instance, blocking=model, parameters={"engine": "compiled"})
    assert forced.status is SolveStatus.INVALID_INPUT
    assert "parameters.engine" in forced.message
    assert "independent blocking model" in forced.message


def test_an_unknown_engine_is_refused_with_the_choices():
    bad = solve(generate_instance(1, 3, 2), parameters={"engine": "gpu"})
    assert bad.status is SolveStatus.INVALID_INPUT
    assert "engine" in bad.message
    assert "compiled" in bad.message


def _metric(rng: np.random.Generator, worlds: int, size: int) -> np.ndarray:
    d = rng.integers(0, 30, (worlds, size, size)).astype(float)
    d = np.minimum(d, d.transpose(0, 2, 1))
    d[:, 1, :] = d[:, :, 1] = np.inf  # an unreachable position
    d[:, np.arange(size), np.arange(size)] = 0.0
    for m in range(size):
        d = np.minimum(d, d[:, :, m, None] + d[:, None, m, :])
    return d


@pytest.mark.parametrize("seed", range(4))
def test_compiled_tables_equal_the_numpy_references_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    worlds, size, n_targets = 3, 9, 5
    d = _metric(rng, worlds, size)
    targets = np.array([1, 2, 4, 6, 7], dtype=np.int64)[:n_targets]
    assert np.array_equal(
        held_karp_table(d, targets, 0), held_karp_table(d, targets, 0, compiled=False)
    )
    stops = np.array([0, *targets])
    leg = np.ascontiguousarray(d[:, stops][:, :, stops])
    via = leg + rng.integers(0, 5, leg.shape).astype(float)
    table = held_karp_table(leg, np.arange(1, len(stops)), 0)
    reference = _toll_table(table, leg, via, compiled=False)
    assert np.array_equal(_toll_table(table, leg, via), reference)
    ends = rng.integers(0, size, (4, 2))
    costs = rng.integers(0, 10, 4).astype(float)
    active = rng.random((worlds, 4)) < 0.6
    assert np.array_equal(
        insert_edges(d, ends, costs, active), insert_edges(d, ends, costs, active, compiled=False)
    )


def test_the_lifted_limits_take_fifteen_targets_and_twenty_edges():
    """Within the limits a solve gives a policy and its bound; a time limit gives an anytime
    answer. One target more is refused, naming the limit."""
    instance = generate_instance(0, 15, 20)
    result = solve(instance, time_limit_s=3)
    assert result.status in (SolveStatus.EXACT, SolveStatus.APPROXIMATE)
    assert result.search.engine == "compiled"
    assert result.lower_bound is not None and result.expected_cost is not None
    assert result.lower_bound <= result.expected_cost + 1e-6
    over = generate_instance(0, 16, 4)
    refused = solve(over)
    assert refused.status is SolveStatus.INVALID_INPUT
    assert "limit of 15" in refused.message


@PROPERTY
@given(small_instances(max_nodes=8, max_stochastic=5, max_targets=5), st.sampled_from([1, 1 << 24]))
def test_compiled_border_regions_equal_the_python_reference(instance, budget):
    problem = Problem(instance)
    bound = ClairvoyantBound(problem, table_budget=budget)
    worlds = 1 << len(bound.conditioned)
    open_in = np.ones((worlds, problem.k), dtype=bool)
    for j, edge in enumerate(bound.conditioned):
        open_in[:, edge] = ((np.arange(worlds) >> j) & 1).astype(bool)
    conditioned = np.zeros(problem.k, dtype=bool)
    conditioned[bound.conditioned] = True
    fast = (bound.region_targets.copy(), bound.region_border.copy())
    bound._border_regions(open_in, conditioned, compiled=False)
    assert np.array_equal(fast[0], bound.region_targets)
    assert np.array_equal(fast[1], bound.region_border)


def test_a_compiled_solve_does_the_same_work_however_busy_the_machine():
    """The stronger-bound schedule counts expansions, not seconds: the same instance gives
    the same search (levels, expansions, policy) on every run."""
    instance = generate_instance(202316439, 9, 10)  # needs two stronger bounds
    runs = [solve(instance) for _ in range(3)]
    assert runs[0].search.restarts > 0
    assert len({(r.search.restarts, r.search.expanded, r.search.nodes) for r in runs}) == 1
    assert len({repr(r.policy) for r in runs}) == 1


@PROPERTY
@given(
    small_instances(max_nodes=8, max_stochastic=5, max_targets=5),
    st.sampled_from([1, 1 << 11, 1 << 24]),
    st.sampled_from([0.0, math.inf]),
)
def test_the_compiled_bound_builds_the_python_references_tables(instance, budget, share):
    """`bound_tables` and `tour_changes` (worlds grown edge by edge, the sure targets by
    reachability) give the NumPy set-up's tables to the last bit, in every partial world,
    and so the same edges are chosen to condition on."""
    problem = Problem(instance)
    fast = ClairvoyantBound(problem, table_budget=budget, choice_share=share)
    reference = ClairvoyantBound(problem, table_budget=budget, compiled=False, choice_share=share)
    assert np.array_equal(
        ClairvoyantBound.edge_impact(problem), ClairvoyantBound.edge_impact(problem, compiled=False)
    )
    for name in ("conditioned", "sure_targets", "hopeful_targets", "leg", "via", "table"):
        assert np.array_equal(getattr(fast, name), getattr(reference, name)), name
    assert np.array_equal(fast.proof_table, reference.proof_table)


@PROPERTY
@given(small_instances(max_nodes=10, max_stochastic=3, max_targets=4))
def test_the_compiled_shortest_paths_equal_scipys(instance):
    """`all_pairs` replaces scipy's Dijkstra and components: the same distances, next hops
    and labels, so every route the planner writes is the one it wrote before."""
    problem = Problem(instance)
    fast = problem.metric(0)
    slow = problem._deterministic_metric(compiled=False)
    assert np.array_equal(fast.full, slow.full)
    assert np.array_equal(fast.hop, slow.hop)
    n, labels = connected_components(problem._det_graph(), directed=False)
    assert problem.n_components == n
    assert problem.component == labels.tolist()


def test_edges_chosen_for_the_root_find_the_region_the_impact_ranking_misses():
    """15 targets x 20 edges, seed 0: flipping one edge with every other open, the ranking
    by impact misses the edge that decides whether most targets are surely reachable, and
    its three edges bound the start at 25.8 km. Chosen one at a time for the bound at the
    start, the three edges bound it 23 % higher, and the bound stays admissible."""
    problem = Problem(generate_instance(0, 15, 20))
    root = State(problem.pos_of[problem.start], 0, 0, 0)
    impact = ClairvoyantBound.edge_impact(problem)
    ranked = ClairvoyantBound(problem, table_budget=1 << 26, impact=impact)
    chosen = ClairvoyantBound(
        problem, table_budget=1 << 26, impact=impact, choice_share=CHOICE_SHARE
    )
    assert len(chosen.conditioned) == len(ranked.conditioned) == 3
    assert 19 in chosen.conditioned and 19 not in ranked.conditioned
    at_start = CompiledAOStar(problem, root, chosen).lower_bound
    assert at_start > 1.2 * CompiledAOStar(problem, root, ranked).lower_bound
    # Admissible: below the expected cost of a policy the solver finds (38 975 m in 60 s).
    policy = solve(problem.instance, parameters={"max_expansions": 2000})
    assert policy.expected_cost is not None and at_start <= policy.expected_cost
