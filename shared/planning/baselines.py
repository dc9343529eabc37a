"""The seed paper's baselines (Section IV) and the privileged planner.

Each baseline is an optimistic online rule: it plans as if every ambiguous edge were open,
follows the plan until the first ambiguous edge on it, attempts that edge and replans.

- `greedy`: head for the nearest remaining target;
- `tsp`: head for the first target of the optimistic Held-Karp tour, re-toured after each step;
- `cr`: modified cyclic routing: a Christofides order fixed at the outset, visited in turn,
  skipping targets found unreachable.

The privileged planner knows the world in advance and drives the best tour of it; its expected
cost is the floor every policy is measured against (regret).
"""

from __future__ import annotations

from collections.abc import Callable
from itertools import pairwise

import numpy as np

from shared.planning.heuristic import insert_edges
from shared.planning.model import Action, Attempt, Finish, Goto, State
from shared.planning.problem import Problem, bits
from shared.planning.tsp import held_karp_table

__all__ = ["BASELINES", "cr_rule", "greedy_rule", "privileged_expected_cost", "tsp_rule"]

Rule = Callable[[State], Action]


def _head_for(problem: Problem, state: State, node: int) -> Action:
    """Follow the optimistic shortest path to `node` up to its first ambiguous edge."""
    path, _ = problem.optimistic(state.blocked).path(state.pos, node)
    known = state.open | state.blocked
    for a, b in pairwise(path):
        edge, _ = problem.edge_at[frozenset((a, b))]
        if edge >= 0 and not known >> edge & 1:
            return Attempt(edge, 0 if problem.stochastic[edge].u == a else 1)
    if node == problem.start:
        return Finish()
    return Goto(problem.pos_of[node])


def greedy_rule(problem: Problem) -> Rule:
    """Nearest remaining target first (optimistic distances), replanned at every step."""

    def rule(state: State) -> Action:
        required = problem.required(state.visited, state.blocked)
        if not required:
            return _head_for(problem, state, problem.start)
        dist = problem.optimistic(state.blocked).dist[state.pos]
        nearest = min(bits(required), key=lambda i: (dist[problem.targets[i]], i))
        return _head_for(problem, state, problem.targets[nearest])

    return rule


def tsp_rule(problem: Problem) -> Rule:
    """The optimistic best tour, re-toured after each discovery."""

    def rule(state: State) -> Action:
        required = problem.required(state.visited, state.blocked)
        if not required:
            return _head_for(problem, state, problem.start)
        metric = problem.optimistic(state.blocked)
        order = metric.tour_route(state.pos, required)
        return _head_for(problem, state, problem.targets[order[0]])

    return rule


def cr_rule(problem: Problem, root: State) -> Rule:
    """Modified cyclic routing: a Christofides order of the targets, unreachable ones skipped."""
    metric = problem.optimistic(root.blocked)
    stops = [root.pos, *(int(p) for p in problem.target_pos)]
    stops = list(dict.fromkeys(stops))
    if len(stops) <= 3:
        cycle = stops
    else:
        import networkx as nx  # only the CR baseline needs it; `plan solve` never does

        graph = nx.Graph()
        for i, a in enumerate(stops):
            for b in stops[i + 1 :]:
                graph.add_edge(a, b, weight=float(metric.pos_dist[a, b]))
        cycle = nx.approximation.christofides(graph, weight="weight")[:-1]
        turn = cycle.index(root.pos)
        cycle = cycle[turn:] + cycle[:turn]
    order = [problem.positions[p] for p in cycle if p != root.pos]
    order = [n for n in order if problem.target_bit[n] >= 0]

    def rule(state: State) -> Action:
        required = problem.required(state.visited, state.blocked)
        for node in order:
            if required >> int(problem.target_bit[node]) & 1:
                return _head_for(problem, state, node)
        return _head_for(problem, state, problem.start)

    return rule


BASELINES: dict[str, Callable[[Problem, State], Rule]] = {
    "greedy": lambda problem, root: greedy_rule(problem),
    "tsp": lambda problem, root: tsp_rule(problem),
    "cr": cr_rule,
}
"""Baseline name -> rule factory, in the order reports list them."""


def privileged_expected_cost(
    problem: Problem, state: State, *, chunk_entries: int = 1 << 22
) -> float:
    """Expected cost of a robot that knows every ambiguous edge's state before it moves."""
    ambiguous = np.array(
        list(bits(problem.all_edges & ~(state.open | state.blocked))), dtype=np.int64
    )
    worlds, probs = problem.blocking.world_distribution(ambiguous, state.open, state.blocked)
    known = problem.known(state.open).pos_dist
    start_pos = problem.pos_of[problem.start]
    stops = np.array(
        list(dict.fromkeys([state.pos, start_pos, *(int(t) for t in problem.target_pos)])),
        dtype=np.int64,
    )
    local = {int(p): i for i, p in enumerate(stops)}
    costs = np.array([e.cost for e in problem.stochastic])[ambiguous]
    ends = problem.edge_pos[ambiguous]
    per_world = (1 << problem.T) * len(stops) + problem.P * problem.P
    chunk = max(1, chunk_entries // per_world)
    total = 0.0
    for lo in range(0, len(worlds), chunk):
        w = worlds[lo : lo + chunk]
        active = ((w[:, None] >> np.arange(len(ambiguous))) & 1).astype(bool)
        metric = insert_edges(
            np.broadcast_to(known, (len(w), problem.P, problem.P)), ends, costs, active
        )
        reach = np.isfinite(metric[:, start_pos, problem.target_pos])
        need = (reach * (1 << np.arange(problem.T, dtype=np.int64))).sum(axis=1) & ~state.visited
        sub = metric[:, stops][:, :, stops]
        table = held_karp_table(
            sub,
            np.array([local[int(t)] for t in problem.target_pos], dtype=np.int64),
            local[start_pos],
        )
        tours = table[np.arange(len(w)), need, local[state.pos]]
        total += float(probs[lo : lo + chunk] @ tours)
    return total
