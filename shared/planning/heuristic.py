"""An admissible heuristic for PCCTP-AO*: the expected cost of a clairvoyant robot.

Fix the outcome of a set `J` of stochastic edges (a *partial world*). Whatever the remaining
edges turn out to be, any policy's walk in that world

- moves only over open edges, so it costs at least its length in the metric where the `J` edges
  take their outcome and every other edge is open (blocked attempts only add cost), and
- visits every unvisited target that is reachable over deterministic edges and the open `J`
  edges alone (such targets are reachable in every completion of the partial world) and ends at
  the start.

So the Held-Karp walk through those targets in that metric is a lower bound in every completion,
and its expectation over the partial worlds consistent with what is known is a lower bound on the
optimal expected cost-to-go: the heuristic never over-estimates. With `J` = every edge it is the
privileged planner's expected cost; `J` is chosen as large as the memory budget allows.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from shared.planning.problem import Problem
from shared.planning.tsp import held_karp_table

__all__ = ["DEFAULT_TABLE_BUDGET", "ClairvoyantBound", "insert_edges"]

DEFAULT_TABLE_BUDGET = 1 << 23
"""Entries (float64) of the world x mask x position table: 64 MiB."""

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def insert_edges(
    dist: FloatArray, ends: IntArray, costs: FloatArray, active: npt.NDArray[np.bool_]
) -> FloatArray:
    """Add undirected edges to metric closures, one edge at a time, in every world at once.

    `dist` is (W, P, P); edge `j` joins positions `ends[j]` with cost `costs[j]` and exists in
    world `w` when `active[w, j]`. Inserting an edge into a closed metric and relaxing every pair
    through it keeps the metric closed, so the result is exact.
    """
    d = dist.copy()
    for j in range(len(ends)):
        a, b = int(ends[j, 0]), int(ends[j, 1])
        rows = np.flatnonzero(active[:, j])
        if rows.size == 0:
            continue
        sub = d[rows]
        via_ab = sub[:, :, a, None] + costs[j] + sub[:, None, b, :]
        via_ba = sub[:, :, b, None] + costs[j] + sub[:, None, a, :]
        d[rows] = np.minimum(sub, np.minimum(via_ab, via_ba))
    return d


class ClairvoyantBound:
    """Expected clairvoyant cost-to-go over partial worlds of the most uncertain edges."""

    def __init__(self, problem: Problem, *, table_budget: int = DEFAULT_TABLE_BUDGET) -> None:
        self.problem = p = problem
        per_world = (1 << p.T) * p.P
        room = max(0, int(math.log2(max(1, table_budget // per_world))))
        # Condition on the edges whose outcome is least predictable.
        by_entropy = sorted(range(p.k), key=lambda e: -min(p.stochastic[e].p_block, 0.5))
        self.conditioned = np.array(sorted(by_entropy[: min(p.k, room)]), dtype=np.int64)
        j = len(self.conditioned)
        worlds = np.arange(1 << j, dtype=np.int64)
        # open_in[w, e]: edge e is open in the metric of partial world w (unconditioned: open).
        open_in = np.ones((len(worlds), p.k), dtype=bool)
        for jj, edge in enumerate(self.conditioned):
            open_in[:, edge] = ((worlds >> jj) & 1).astype(bool)
        ends = p.edge_pos
        costs = np.array([e.cost for e in p.stochastic], dtype=np.float64)
        base = np.broadcast_to(p.det_pos_dist, (len(worlds), p.P, p.P))
        metric = insert_edges(base, ends, costs, open_in)
        # Targets sure to be reachable: deterministic edges and open conditioned edges only.
        sure_open = np.zeros_like(open_in)
        sure_open[:, self.conditioned] = open_in[:, self.conditioned]
        pessimistic = insert_edges(base, ends, costs, sure_open)
        start_pos = p.pos_of[p.start]
        sure = np.isfinite(pessimistic[:, start_pos, p.target_pos])  # (W, T)
        self.sure_targets = (sure * (1 << np.arange(p.T, dtype=np.int64))).sum(axis=1)
        self.table = held_karp_table(metric, p.target_pos, start_pos)  # (W, 2**T, P)
        self._worlds: dict[tuple[int, int], tuple[IntArray, FloatArray]] = {}
        self._cond_mask = sum(1 << int(e) for e in self.conditioned)

    def worlds(self, open_mask: int, blocked_mask: int) -> tuple[IntArray, FloatArray]:
        """Partial worlds consistent with the information vector and their probabilities."""
        key = (open_mask & self._cond_mask, blocked_mask & self._cond_mask)
        found = self._worlds.get(key)
        if found is None:
            found = self.problem.blocking.world_distribution(self.conditioned, *key)
            self._worlds[key] = found
        return found

    def __call__(self, pos: int, visited: int, open_mask: int, blocked_mask: int) -> float:
        """Lower bound on the optimal expected cost-to-go of one state."""
        worlds, probs = self.worlds(open_mask, blocked_mask)
        masks = self.sure_targets[worlds] & ~visited
        return float(probs @ self.table[worlds, masks, pos])

    def many(
        self, pos: IntArray, visited: IntArray, open_mask: int, blocked_mask: int
    ) -> FloatArray:
        """The bound for several states sharing one information vector."""
        worlds, probs = self.worlds(open_mask, blocked_mask)
        masks = self.sure_targets[worlds][None, :] & ~visited[:, None]
        values: FloatArray = self.table[worlds[None, :], masks, pos[:, None]] @ probs
        return values
