"""PCCTP-AO*: best-first search of the AND/OR graph of information states.

OR nodes are states (where the robot is, what it has visited, what it knows); their choices are
the macro-actions of `shared.planning.model`. An attempt is an AND node whose two outcomes are
weighted by the blocking model. States reached along different branches are merged
(transpositions), so the search graph is an acyclic AO graph rather than a tree.

Each iteration follows the currently best choices from the root to an unexpanded state, expands
it, and revises the values of its ancestors in reverse topological order. Values are lower
bounds throughout (the heuristic is admissible, see `heuristic.py`), so when the root is solved
its value is the optimal expected cost.
"""

from __future__ import annotations

import heapq
import time
from collections.abc import Callable
from dataclasses import dataclass

from shared.planning.heuristic import ClairvoyantBound
from shared.planning.model import (
    Action,
    Attempt,
    Goto,
    State,
    attempt_outcomes,
    finish_cost,
    goto_outcome,
    legal_actions,
)
from shared.planning.problem import Problem

__all__ = ["AOStar", "SearchStats"]

_INF = float("inf")
TIPS_PER_ITERATION = 4
"""Tips of the best partial policy expanded between two revisions."""


class _Node:
    __slots__ = ("actions", "best", "expanded", "f", "h", "parents", "solved", "state")

    def __init__(self, state: State, h: float) -> None:
        self.state = state
        self.h = h
        self.f = h
        self.solved = False
        self.expanded = False
        self.actions: list[_Edge] = []
        self.best: _Edge | None = None
        self.parents: list[_Node] = []


class _Edge:
    """One macro-action out of an OR node, with its cost terms and successor nodes."""

    __slots__ = ("action", "c_blocked", "c_open", "closed", "kind", "open", "p", "travel")

    def __init__(self, action: Action) -> None:
        self.action = action
        self.kind = 0 if isinstance(action, Goto) else 1 if isinstance(action, Attempt) else 2
        self.travel = 0.0
        self.p = 0.0
        self.c_open = 0.0
        self.c_blocked = 0.0
        self.open: _Node | None = None
        self.closed: _Node | None = None

    def value(self) -> float:
        if self.kind == 0:
            assert self.open is not None
            return self.travel + self.open.f
        if self.kind == 1:
            assert self.open is not None and self.closed is not None
            return (
                self.travel
                + (1 - self.p) * (self.c_open + self.open.f)
                + self.p * (self.c_blocked + self.closed.f)
            )
        return self.travel

    def solved(self) -> bool:
        if self.kind == 0:
            assert self.open is not None
            return self.open.solved
        if self.kind == 1:
            assert self.open is not None and self.closed is not None
            return self.open.solved and self.closed.solved
        return True


@dataclass
class SearchStats:
    """What the search did: states created and expanded, seconds, how strong its bound was."""

    nodes: int = 0
    expanded: int = 0
    seconds: float = 0.0
    restarts: int = 0
    conditioned_edges: int = 0
    engine: str = "python"
    """Which search core ran: `compiled` or `python`."""


class AOStar:
    """The search over one problem from one root state."""

    def __init__(self, problem: Problem, root: State, bound: ClairvoyantBound) -> None:
        self.problem = problem
        self.bound = bound
        self.nodes: dict[State, _Node] = {}
        self.stats = SearchStats()
        self._home = problem.pos_of[problem.start]
        self.root = self._node(root)

    def _node(self, state: State) -> _Node:
        """The node of a state, created (with its heuristic value) when new."""
        self._create_children(state, [state])
        return self.nodes[state]

    @property
    def lower_bound(self) -> float:
        return self.root.f

    def run(self, deadline: float | None = None, max_expansions: int | None = None) -> bool:
        """Search until the root is solved (True) or the budget runs out (False)."""
        started = time.perf_counter()
        try:
            while not self.root.solved:
                if deadline is not None and time.perf_counter() >= deadline:
                    return False
                if max_expansions is not None and self.stats.expanded >= max_expansions:
                    return False
                tips = self._select_tips(TIPS_PER_ITERATION)
                for tip in tips:
                    self._expand(tip)
                self._revise(tips)
            return True
        finally:
            self.stats.seconds += time.perf_counter() - started

    def _select_tips(self, limit: int) -> list[_Node]:
        """Unexpanded states of the current best partial policy, most probable first."""
        tips: list[_Node] = []
        seen: set[int] = set()
        stack: list[tuple[float, _Node]] = [(1.0, self.root)]
        while stack and len(tips) < limit:
            prob, node = stack.pop()
            if node.solved or id(node) in seen:
                continue
            seen.add(id(node))
            if not node.expanded:
                tips.append(node)
                continue
            edge = node.best
            assert edge is not None
            if edge.kind == 0:
                assert edge.open is not None
                stack.append((prob, edge.open))
            elif edge.kind == 1:
                assert edge.open is not None and edge.closed is not None
                # Push the likelier outcome last so that it is refined first.
                first, second = (
                    (edge.open, edge.closed) if edge.p > 0.5 else (edge.closed, edge.open)
                )
                stack.append((prob, first))
                stack.append((prob, second))
        return tips

    def _expand(self, node: _Node) -> None:
        p = self.problem
        state = node.state
        edges: list[tuple[_Edge, State | None, State | None]] = []
        for action in legal_actions(p, state):
            edge = _Edge(action)
            s_open = s_blocked = None
            if isinstance(action, Goto):
                edge.travel, s_open = goto_outcome(p, state, action)
            elif isinstance(action, Attempt):
                travel, prob, c_open, s_open, c_blocked, s_blocked = attempt_outcomes(
                    p, state, action
                )
                edge.travel, edge.p, edge.c_open, edge.c_blocked = travel, prob, c_open, c_blocked
            else:
                cost = finish_cost(p, state)
                assert cost is not None
                edge.travel = cost
            edges.append((edge, s_open, s_blocked))
        self._create_children(state, [s for _, a, b in edges for s in (a, b) if s is not None])
        for edge, s_open, s_blocked in edges:
            if s_open is not None:
                edge.open = self.nodes[s_open]
                edge.open.parents.append(node)
            if s_blocked is not None:
                edge.closed = self.nodes[s_blocked]
                edge.closed.parents.append(node)
            node.actions.append(edge)
        node.expanded = True
        self.stats.expanded += 1

    def _create_children(self, parent: State, states: list[State]) -> None:
        """Create the nodes not seen yet, with their heuristic values in one evaluation."""
        fresh: list[State] = []
        required: list[int] = []
        for state in dict.fromkeys(states):
            if state in self.nodes:
                continue
            need = self.problem.required(state.visited, state.blocked)
            if not need and state.pos == self._home:  # the mission is over
                node = _Node(state, 0.0)
                node.solved = node.expanded = True
                self.nodes[state] = node
                self.stats.nodes += 1
            else:
                fresh.append(state)
                required.append(need)
        if not fresh:
            return
        values = self.bound.family(
            parent.open,
            parent.blocked,
            [s.pos for s in fresh],
            [s.visited for s in fresh],
            [s.open for s in fresh],
            [s.blocked for s in fresh],
            required,
        )
        for state, h in zip(fresh, values, strict=True):
            self.nodes[state] = _Node(state, float(h))
            self.stats.nodes += 1

    def _update(self, node: _Node) -> bool:
        """Back up a node's value from its actions; True when its value or status changed."""
        best: _Edge | None = None
        best_value = _INF
        best_solved = False
        for edge in node.actions:
            value = edge.value()
            tol = 1e-12 * max(1.0, abs(best_value)) if best_value < _INF else 0.0
            if value < best_value - tol:
                best, best_value, best_solved = edge, value, edge.solved()
            elif not best_solved and value <= best_value + tol and edge.solved():
                # Among equal values prefer a finished branch: the search ends sooner.
                best, best_value, best_solved = edge, value, True
        node.best = best
        new_f = best_value if best_solved else max(best_value, node.h)
        changed = new_f != node.f or best_solved != node.solved
        node.f, node.solved = new_f, best_solved
        return changed

    def _revise(self, starts: list[_Node]) -> None:
        """Propagate changes from freshly expanded nodes to every ancestor, deepest first."""
        queue = [(-n.state.level, id(n), n) for n in starts]
        heapq.heapify(queue)
        queued = {id(n) for n in starts}
        fresh = set(queued)
        while queue:
            _, _, node = heapq.heappop(queue)
            queued.discard(id(node))
            if self._update(node) or id(node) in fresh:
                for parent in node.parents:
                    if id(parent) not in queued:
                        queued.add(id(parent))
                        heapq.heappush(queue, (-parent.state.level, id(parent), parent))

    def choose(self, fallback: Callable[[State], Action]) -> Callable[[State], Action]:
        """A rule for the tree builder: the search's best choice, or `fallback` off the graph."""

        def rule(state: State) -> Action:
            node = self.nodes.get(state)
            if node is not None and node.expanded and node.best is not None:
                return node.best.action
            return fallback(state)

        return rule
