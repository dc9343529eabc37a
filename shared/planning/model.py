"""States, macro-actions and their outcomes: the decision model every planner here shares.

A state is where the robot stands (a position index), which targets it has visited and what it
knows of the stochastic edges. Between two attempts the robot only travels over what it knows,
so every policy is a sequence of three macro-actions:

- `Goto(pos)`: travel the shortest known path to an unvisited target (targets passed on the way
  count as visited);
- `Attempt(edge, side)`: travel to endpoint `side` (0 = `u`, 1 = `v`) of an ambiguous edge and
  try it, which branches on its outcome;
- `Finish()`: visit the remaining targets over known edges by the best tour and return home.

Any walk between attempts costs at least the sum of shortest paths between the targets it first
visits, so these macro-actions lose nothing: the optimum over them is the optimum over walks.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

from shared.planning.problem import Problem, bits

__all__ = [
    "Action",
    "Attempt",
    "Finish",
    "Goto",
    "State",
    "TreeBuilder",
    "TreeTimeout",
    "attempt_outcomes",
    "finish_cost",
    "finish_route",
    "goto_outcome",
    "is_terminal",
    "legal_actions",
]


class State(NamedTuple):
    """An information state: position index, visited-target mask, open and blocked edge masks.

    A tuple, so that hashing (the search merges states in a dict) runs at C speed.
    """

    pos: int
    visited: int
    open: int
    blocked: int

    @property
    def level(self) -> int:
        """Strictly grows along every action, so the decision graph is acyclic."""
        return self.visited.bit_count() + self.open.bit_count() + self.blocked.bit_count()


@dataclass(frozen=True, slots=True)
class Goto:
    pos: int


@dataclass(frozen=True, slots=True)
class Attempt:
    edge: int
    side: int


@dataclass(frozen=True, slots=True)
class Finish:
    pass


Action = Goto | Attempt | Finish


def is_terminal(problem: Problem, state: State) -> bool:
    """The mission is over: at the start with every still-reachable target visited."""
    return state.pos == problem.pos_of[problem.start] and not problem.required(
        state.visited, state.blocked
    )


def goto_outcome(problem: Problem, state: State, action: Goto) -> tuple[float, State]:
    """Cost and resulting state of travelling the known shortest path to a position."""
    metric = problem.known(state.open)
    _, passed = metric.path(state.pos, problem.positions[action.pos])
    cost = float(metric.pos_dist[state.pos, action.pos])
    return cost, State(action.pos, state.visited | passed, state.open, state.blocked)


def attempt_outcomes(
    problem: Problem, state: State, action: Attempt
) -> tuple[float, float, float, State, float, State]:
    """(travel cost, p_blocked, cost if open, state if open, cost if blocked, state if blocked)."""
    metric = problem.known(state.open)
    ends = problem.edge_pos[action.edge]
    here, there = int(ends[action.side]), int(ends[1 - action.side])
    _, passed = metric.path(state.pos, problem.positions[here])
    travel = float(metric.pos_dist[state.pos, here])
    edge = problem.stochastic[action.edge]
    bit = 1 << action.edge
    visited = state.visited | passed
    arrived = visited | problem.visited_mask([problem.positions[there]])
    p = problem.blocking.p_blocked(action.edge, state.open, state.blocked)
    return (
        travel,
        p,
        edge.cost,
        State(there, arrived, state.open | bit, state.blocked),
        edge.blocked_cost,
        State(here, visited, state.open, state.blocked | bit),
    )


def finish_cost(problem: Problem, state: State) -> float | None:
    """Cost of touring the remaining targets over known edges and returning; None if some
    remaining target is reachable only through an ambiguous edge."""
    metric = problem.known(state.open)
    required = problem.required(state.visited, state.blocked)
    if required & ~metric.reach_targets:
        return None
    return metric.tour(state.pos, required)


def finish_route(problem: Problem, state: State) -> list[int]:
    """Node path of the `Finish` tour from the state's position back to the start."""
    metric = problem.known(state.open)
    required = problem.required(state.visited, state.blocked)
    order = metric.tour_route(state.pos, required)
    route = [problem.positions[state.pos]]
    here = state.pos
    for i in order:
        target_pos = int(problem.target_pos[i])
        route += metric.path(here, problem.positions[target_pos])[0][1:]
        here = target_pos
    route += metric.path(here, problem.start)[0][1:]
    return route


def legal_actions(problem: Problem, state: State) -> list[Action]:
    """Every macro-action worth considering in a non-terminal state."""
    metric = problem.known(state.open)
    reach = metric.pos_dist[state.pos]
    required = problem.required(state.visited, state.blocked)
    actions: list[Action] = []
    ambiguous = problem.all_edges & ~(state.open | state.blocked)
    for edge in bits(ambiguous):
        ends = problem.edge_pos[edge]
        a_known, b_known = reach[ends[0]] < float("inf"), reach[ends[1]] < float("inf")
        if (
            a_known
            and b_known
            and (metric.pos_dist[ends[0], ends[1]] <= problem.stochastic[edge].cost)
        ):
            continue  # joins nothing new and is no shorter: trying it can only cost
        if a_known:
            actions.append(Attempt(edge, 0))
        if b_known:
            actions.append(Attempt(edge, 1))
    if actions:
        # With no attempt possible, the best tour (Finish) is all that is left to decide.
        for i in bits(required & metric.reach_targets):
            actions.append(Goto(int(problem.target_pos[i])))
    if finish_cost(problem, state) is not None:
        actions.append(Finish())
    return actions


class TreeTimeout(Exception):
    """A tree walk with a deadline ran past it."""


class TreeBuilder:
    """Turns a rule `state -> action` into a policy tree in the exchange format.

    Consecutive `Goto`s merge into one decision's path; an `Attempt` ends a decision with one
    subtree per outcome. The tree's expected cost comes out of the same walk.
    """

    def __init__(
        self,
        problem: Problem,
        choose: Callable[[State], Action],
        deadline: float | None = None,
    ) -> None:
        self.problem = problem
        self.choose = choose
        self.deadline = deadline

    def build(self, state: State) -> tuple[dict[str, Any], float]:
        """The decision tree from `state` and its expected cost.

        With a `deadline` (a `time.perf_counter()` value) the walk gives up once it passes,
        raising `TreeTimeout`: for a candidate tree that is only worth having in time."""
        if self.deadline is not None and time.perf_counter() >= self.deadline:
            raise TreeTimeout
        p = self.problem
        path = [p.positions[state.pos]]
        cost = 0.0
        while not is_terminal(p, state):
            action = self.choose(state)
            if isinstance(action, Goto):
                step, nxt = goto_outcome(p, state, action)
                path += p.known(state.open).path(state.pos, p.positions[action.pos])[0][1:]
                cost += step
                state = nxt
            elif isinstance(action, Finish):
                tour = finish_cost(p, state)
                if tour is None:
                    raise RuntimeError("Finish chosen while a target needs an attempt")
                path += finish_route(p, state)[1:]
                return {"path": [p.ids[n] for n in path]}, cost + tour
            else:
                travel, prob, c_open, s_open, c_blocked, s_blocked = attempt_outcomes(
                    p, state, action
                )
                here = p.positions[int(p.edge_pos[action.edge, action.side])]
                there = p.positions[int(p.edge_pos[action.edge, 1 - action.side])]
                path += p.known(state.open).path(state.pos, here)[0][1:]
                open_tree, open_cost = self.build(s_open)
                blocked_tree, blocked_cost = self.build(s_blocked)
                decision = {
                    "path": [p.ids[n] for n in path],
                    "attempt": [p.ids[here], p.ids[there]],
                    "if_traversable": open_tree,
                    "if_blocked": blocked_tree,
                }
                expected = (1 - prob) * (c_open + open_cost) + prob * (c_blocked + blocked_cost)
                return decision, cost + travel + expected
        return {"path": [p.ids[n] for n in path]}, cost
