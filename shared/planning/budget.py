"""PCCTP under a travel budget: every branch of the policy sails at most `budget_m`.

A battery (or a day) bounds what one mission can sail. The policy must keep a way home within
the budget on every branch, whatever the passages turn out to be: a move is allowed only when,
after it (after either outcome of an attempt), the shortest way home over what is known still
fits in what is left. Among such policies the best one visits the most targets in
expectation, and among those sails the least in expectation: a lexicographic objective,
(expected targets visited, expected travel). When the budget covers the unconstrained
optimum, that is the PCCTP optimum itself.

The state must carry the distance already sailed, so states merge far less than in
PCCTP-AO*: the search is an exhaustive one over (position, visited, known edges, sailed), with
memory, and it is meant for the lake sizes a day's mission has (a handful of targets and
passages). Past `max_states` or the deadline it stops, and the policy comes from a greedy rule
that keeps the same guarantee (nearest target that still lets the boat home, then the
cheapest safe attempt, else home): `approximate`, with its coverage.

The lexicographic order is compatible with expectations (it is a total order preserved by
adding the same vector and scaling by a positive number), so the optimum of each subtree is
the optimum within the whole policy, and the recursion is exact.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.planning.model import (
    Action,
    Attempt,
    Finish,
    Goto,
    State,
    attempt_outcomes,
    goto_outcome,
)
from shared.planning.problem import Problem, bits

__all__ = ["DEFAULT_MAX_STATES", "BudgetResult", "budget_policy", "expected_reachable"]

EPS = 1e-9
DEFAULT_MAX_STATES = 400_000


class _Stop(Exception):
    """The search ran past its state count or its deadline."""


@dataclass(frozen=True)
class _Home:
    """Go home now by the known shortest way, leaving what is left."""


_Action = Goto | Attempt | _Home


@dataclass(frozen=True)
class BudgetResult:
    policy: dict[str, Any]
    expected_cost: float
    expected_visited: float
    expected_reachable: float | None
    """Targets reachable from the start, in expectation over the worlds (None: too many
    worlds to count)."""
    exact: bool
    states: int
    longest_branch_m: float

    @property
    def coverage(self) -> float | None:
        """The expected share of the reachable targets the policy visits."""
        if self.expected_reachable is None:
            return None
        if self.expected_reachable <= 0:
            return 1.0
        share = self.expected_visited / self.expected_reachable
        return 1.0 if abs(share - 1.0) < 1e-9 else min(1.0, share)  # sums of probabilities


def _better(a: tuple[float, float], b: tuple[float, float]) -> bool:
    """More targets visited, then less travel."""
    if a[0] > b[0] + EPS:
        return True
    return abs(a[0] - b[0]) <= EPS and a[1] < b[1] - EPS


class _Search:
    def __init__(
        self,
        problem: Problem,
        budget: float,
        deadline: float | None,
        max_states: int,
        guide: Callable[[State], Action] | None = None,
    ):
        self.p = problem
        self.guide = guide
        self.budget = budget + 1e-6  # a branch that uses the budget to the millimetre fits
        self.deadline = deadline
        self.max_states = max_states
        self.home = problem.pos_of[problem.start]
        self.memo: dict[tuple[State, float], tuple[tuple[float, float], _Action]] = {}

    def _home_m(self, state: State) -> float:
        return float(self.p.known(state.open).pos_dist[state.pos, self.home])

    def actions(self, state: State, used: float) -> list[tuple[_Action, Any]]:
        """The moves that keep a way home within the budget, each with what it leads to:
        (cost, next state) for a Goto, the attempt's outcomes for an Attempt."""
        p = self.p
        metric = p.known(state.open)
        reach = metric.pos_dist[state.pos]
        out: list[tuple[_Action, Any]] = [(_Home(), None)]
        for i in bits(p.all_targets & ~state.visited):
            pos = int(p.target_pos[i])
            if not np.isfinite(reach[pos]):
                continue
            cost, nxt = goto_outcome(p, state, Goto(pos))
            if used + cost + self._home_m(nxt) <= self.budget:
                out.append((Goto(pos), (cost, nxt)))
        for edge in bits(p.all_edges & ~(state.open | state.blocked)):
            ends = p.edge_pos[edge]
            for side in (0, 1):
                if not np.isfinite(reach[ends[side]]):
                    continue
                action = Attempt(edge, side)
                outcome = attempt_outcomes(p, state, action)
                travel, _, c_open, s_open, c_blocked, s_blocked = outcome
                fits_open = used + travel + c_open + self._home_m(s_open) <= self.budget
                fits_blocked = used + travel + c_blocked + self._home_m(s_blocked) <= self.budget
                if fits_open and fits_blocked:
                    out.append((action, outcome))
        return out

    def home_value(self, state: State) -> tuple[float, float]:
        metric = self.p.known(state.open)
        _, passed = metric.path(state.pos, self.p.start)
        return float((state.visited | passed).bit_count()), self._home_m(state)

    def value(self, state: State, used: float) -> tuple[tuple[float, float], _Action]:
        key = (state, round(used, 6))
        found = self.memo.get(key)
        if found is not None:
            return found
        if len(self.memo) >= self.max_states or (
            self.deadline is not None
            and len(self.memo) % 256 == 0
            and time.perf_counter() > self.deadline
        ):
            raise _Stop
        best: tuple[float, float] = self.home_value(state)
        choice: _Action = _Home()
        for action, outcome in self.actions(state, used):
            if isinstance(action, _Home):
                continue
            if isinstance(action, Goto):
                cost, nxt = outcome
                (cov, rest), _ = self.value(nxt, used + cost)
                candidate = (cov, cost + rest)
            else:
                travel, prob, c_open, s_open, c_blocked, s_blocked = outcome
                (cov_o, rest_o), _ = self.value(s_open, used + travel + c_open)
                (cov_b, rest_b), _ = self.value(s_blocked, used + travel + c_blocked)
                candidate = (
                    (1 - prob) * cov_o + prob * cov_b,
                    travel + (1 - prob) * (c_open + rest_o) + prob * (c_blocked + rest_b),
                )
            if _better(candidate, best):
                best, choice = candidate, action
        self.memo[key] = (best, choice)
        return best, choice

    def guided(self, state: State, used: float) -> _Action:
        """The unconstrained policy's move where the budget allows it (its Finish taken one
        target at a time, in its tour's order), else the greedy rule's."""
        assert self.guide is not None
        options = self.actions(state, used)
        wanted = self.guide(state)
        if isinstance(wanted, Finish):
            metric = self.p.known(state.open)
            required = self.p.required(state.visited, state.blocked) & metric.reach_targets
            if not required:
                return _Home()
            order = metric.tour_route(state.pos, required)
            wanted = Goto(int(self.p.target_pos[order[0]]))
        if any(a == wanted for a, _ in options):
            return wanted
        return self.greedy(state, used, options)

    def greedy(
        self, state: State, used: float, options: list[tuple[_Action, Any]] | None = None
    ) -> _Action:
        """Nearest target that lets the boat home, else the cheapest safe attempt, else home."""
        options = self.actions(state, used) if options is None else options
        gotos = [(o[0], a) for a, o in options if isinstance(a, Goto)]
        if gotos:
            return min(gotos, key=lambda t: t[0])[1]
        attempts = [(o[0], a) for a, o in options if isinstance(a, Attempt)]
        if attempts:
            return min(attempts, key=lambda t: t[0])[1]
        return _Home()


Rule = Callable[["_Search", State, float], _Action]


def _searched(search: _Search, state: State, used: float) -> _Action:
    return search.value(state, used)[1]


def _greedy(search: _Search, state: State, used: float) -> _Action:
    return search.greedy(state, used)


def _guided(search: _Search, state: State, used: float) -> _Action:
    return search.guided(state, used)


def _tree(
    search: _Search, state: State, used: float, rule: Rule
) -> tuple[dict[str, Any], float, float, float]:
    """The decision tree from (state, used) under `rule`: (tree, expected cost, expected
    visited, the longest branch's travel from here)."""
    p = search.p
    path = [p.positions[state.pos]]
    cost = 0.0
    while True:
        action = rule(search, state, used)
        metric = p.known(state.open)
        if isinstance(action, _Home):
            route, _ = metric.path(state.pos, p.start)
            covered, home = search.home_value(state)
            path += route[1:]
            return {"path": [p.ids[n] for n in path]}, cost + home, covered, cost + home
        if isinstance(action, Goto):
            step, nxt = goto_outcome(p, state, action)
            path += metric.path(state.pos, p.positions[action.pos])[0][1:]
            cost, used, state = cost + step, used + step, nxt
            continue
        travel, prob, c_open, s_open, c_blocked, s_blocked = attempt_outcomes(p, state, action)
        here = p.positions[int(p.edge_pos[action.edge, action.side])]
        there = p.positions[int(p.edge_pos[action.edge, 1 - action.side])]
        path += metric.path(state.pos, here)[0][1:]
        base = used + travel
        t_open, e_open, v_open, l_open = _tree(search, s_open, base + c_open, rule)
        t_blocked, e_blocked, v_blocked, l_blocked = _tree(
            search, s_blocked, base + c_blocked, rule
        )
        decision = {
            "path": [p.ids[n] for n in path],
            "attempt": [p.ids[here], p.ids[there]],
            "if_traversable": t_open,
            "if_blocked": t_blocked,
        }
        expected = (1 - prob) * (c_open + e_open) + prob * (c_blocked + e_blocked)
        visited = (1 - prob) * v_open + prob * v_blocked
        longest = max(c_open + l_open, c_blocked + l_blocked)
        return decision, cost + travel + expected, visited, cost + travel + longest


def expected_reachable(problem: Problem, max_edges: int = 16) -> float | None:
    """Targets reachable from the start, in expectation over the worlds."""
    k = problem.k
    if k > max_edges:
        return None
    free = np.arange(k, dtype=np.int64)
    worlds, probs = problem.blocking.world_distribution(free, 0, 0)
    total = 0.0
    for world, prob in zip(worlds.tolist(), probs.tolist(), strict=True):
        total += prob * problem.metric(int(world)).reach_targets.bit_count()
    return total


def budget_policy(
    problem: Problem,
    root: State,
    budget_m: float,
    *,
    deadline: float | None = None,
    max_states: int = DEFAULT_MAX_STATES,
    guide: Callable[[State], Action] | None = None,
) -> BudgetResult | None:
    """The best policy within the budget from `root`; None when not even the way home from
    `root` fits in it. `guide` (the unconstrained optimum's rule) makes a better fallback
    when the search cannot finish: the better of it and the greedy rule is kept."""
    search = _Search(problem, budget_m, deadline, max_states, guide)
    if search._home_m(root) > search.budget:
        return None
    exact = True
    try:
        search.value(root, 0.0)
    except _Stop:
        exact = False
    if exact:
        tree, cost, visited, longest = _tree(search, root, 0.0, _searched)
    else:
        candidates = [_tree(search, root, 0.0, _greedy)]
        if guide is not None:
            candidates.append(_tree(search, root, 0.0, _guided))
        tree, cost, visited, longest = candidates[0]
        for candidate in candidates[1:]:
            if _better((candidate[2], candidate[1]), (visited, cost)):
                tree, cost, visited, longest = candidate
    return BudgetResult(
        policy={"expected_cost": cost, "root": tree},
        expected_cost=cost,
        expected_visited=visited,
        expected_reachable=expected_reachable(problem),
        exact=exact,
        states=len(search.memo),
        longest_branch_m=longest,
    )
