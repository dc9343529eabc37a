"""The compiled search core behind `AOStar`'s interface.

`_core.pyx` is PCCTP-AO* and the clairvoyant bound's lookups in C++ (built by Cython at
install time, as scikit-learn builds its extensions). It takes the same compiled `Problem`
and the same `ClairvoyantBound` tables as the Python search, which stays as the readable
reference: the tests check that both, and the exhaustive DP, agree.

It applies when the blocking model is the independent one and the problem fits its state
encoding (positions, targets and edges as bits of one 64-bit key); `unavailable_reason`
says why not when it does not.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from shared.planning.aostar import TIPS_PER_ITERATION, SearchStats
from shared.planning.heuristic import ClairvoyantBound
from shared.planning.model import Action, Attempt, Finish, Goto, State
from shared.planning.native import IMPORT_ERROR, core
from shared.planning.problem import IndependentBlocking, Problem

__all__ = ["AVAILABLE", "CompiledAOStar", "unavailable_reason"]

AVAILABLE = core is not None
"""Whether the extension is built (`pip install -e .` builds it; a C++ compiler is needed)."""

MAX_POSITIONS = 255
MAX_TARGETS = 16
MAX_EDGES = 20


def unavailable_reason(problem: Problem) -> str:
    """Why the compiled core cannot search this problem ('' when it can)."""
    if not AVAILABLE:
        return f"the compiled core is not built ({IMPORT_ERROR}); run `pip install -e .`"
    if type(problem.blocking) is not IndependentBlocking:  # a subclass may change p_blocked
        return "only the independent blocking model is compiled"
    if problem.P > MAX_POSITIONS or problem.T > MAX_TARGETS or problem.k > MAX_EDGES:
        return (
            f"{problem.P} positions, {problem.T} targets, {problem.k} stochastic edges: over "
            f"the compiled core's {MAX_POSITIONS}, {MAX_TARGETS} and {MAX_EDGES}"
        )
    return ""


def _problem_arrays(problem: Problem) -> dict[str, Any]:
    p = problem
    det = p.metric(0)
    labels = p.component
    return {
        "n": p.n,
        "P": p.P,
        "T": p.T,
        "k": p.k,
        "home": p.pos_of[p.start],
        "positions": list(p.positions),
        "target_pos": p.target_pos.tolist(),
        "stop_pos": p.stop_pos.tolist(),
        "edge_u": [e.u for e in p.stochastic],
        "edge_v": [e.v for e in p.stochastic],
        "edge_pos_a": p.edge_pos[:, 0].tolist(),
        "edge_pos_b": p.edge_pos[:, 1].tolist(),
        "edge_cost": [e.cost for e in p.stochastic],
        "edge_blocked_cost": [e.blocked_cost for e in p.stochastic],
        "p_block": [e.p_block for e in p.stochastic],
        "det_full": det.full,
        "det_hop": det.hop,
        "node_target_bit": p.target_bit.tolist(),
        "n_comp": p.n_components,
        "home_comp": labels[p.start],
        "comp_of_target": [labels[t] for t in p.targets],
        "edge_comp_a": [labels[e.u] for e in p.stochastic],
        "edge_comp_b": [labels[e.v] for e in p.stochastic],
    }


def _bound_arrays(bound: ClairvoyantBound) -> dict[str, Any]:
    def dense(a: Any) -> Any:
        return np.ascontiguousarray(a, dtype=np.float64)

    return {
        "conditioned": bound.conditioned.tolist(),
        "sure_targets": bound.sure_targets.tolist(),
        "hopeful_targets": bound.hopeful_targets.tolist(),
        "region_targets": np.ascontiguousarray(bound.region_targets, dtype=np.uint32),
        "region_border": np.ascontiguousarray(bound.region_border, dtype=np.uint32),
        "has_regions": bool(bound.region_border.any()),
        "stop_of": bound.stop_of.tolist(),
        "table": dense(bound.table),
        "proof_table": dense(bound.proof_table),
        "leg": dense(bound.leg),
        "via": dense(bound.via),
    }


class CompiledAOStar:
    """`AOStar` with the search in the compiled core: same inputs, statuses and choices."""

    def __init__(self, problem: Problem, root: State, bound: ClairvoyantBound) -> None:
        reason = unavailable_reason(problem)
        if reason:
            raise ValueError(reason)
        assert core is not None
        self.problem = problem
        self.bound = bound
        self.stats = SearchStats(engine="compiled")
        self._core = core.Search(_problem_arrays(problem), _bound_arrays(bound), tuple(root))

    @property
    def lower_bound(self) -> float:
        return float(self._core.lower_bound)

    def run(self, deadline: float | None = None, max_expansions: int | None = None) -> bool:
        """Search until the root is solved (True) or the budget runs out (False)."""
        started = time.perf_counter()
        try:
            return bool(
                self._core.run(
                    time.perf_counter,
                    float("inf") if deadline is None else deadline,
                    -1 if max_expansions is None else max_expansions,
                    TIPS_PER_ITERATION,
                )
            )
        finally:
            self.stats.seconds += time.perf_counter() - started
            self.stats.expanded = int(self._core.expanded)
            self.stats.nodes = int(self._core.node_count)

    def heuristic(self, state: State) -> float:
        """The compiled bound of one state (the tests compare it with `ClairvoyantBound`)."""
        return float(self._core.heuristic(*state))

    def choose(self, fallback: Callable[[State], Action]) -> Callable[[State], Action]:
        """A rule for the tree builder: the search's best choice, or `fallback` off the graph."""

        def rule(state: State) -> Action:
            best = self._core.best(*state)
            if best is None:
                return fallback(state)
            kind, a, b = best
            if kind == 0:
                return Goto(a)
            if kind == 1:
                return Attempt(a, b)
            return Finish()

        return rule
