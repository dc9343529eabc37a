"""Exhaustive dynamic programming over every information state: the reference for small cases.

It shares nothing with the search but the instance and its blocking model: the robot moves
node by node (over the metric closure of what it knows), attempts edges at their endpoints,
and the value of every (information vector, visited set, node) is computed bottom-up. Its
cost grows as 3**k * 2**T * n**2, so it is meant for instances with a handful of stochastic edges.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from shared.planning.blocking import BlockingModel, blocking_model
from shared.planning.instance import Instance, NodeId

__all__ = ["ExhaustiveDP", "exhaustive_expected_cost"]

FloatArray = npt.NDArray[np.float64]


class ExhaustiveDP:
    """Values of every information state of one instance, computed layer by layer on demand."""

    def __init__(self, instance: Instance, blocking: BlockingModel | None = None) -> None:
        self.ids = [node.id for node in instance.nodes]
        index = {node_id: i for i, node_id in enumerate(self.ids)}
        self.n = n = len(self.ids)
        self.start = index[instance.start]
        self.det = np.full((n, n), np.inf)
        np.fill_diagonal(self.det, 0.0)
        self.edges: list[tuple[int, int, float, float, float]] = []
        for e in instance.edges:
            u, v = index[e.u], index[e.v]
            if e.stochastic:
                self.edges.append((u, v, e.cost, e.attempt_cost_blocked, e.p_block))
            else:
                self.det[u, v] = self.det[v, u] = e.cost
        self.k = len(self.edges)
        self.targets = [index[t] for t in instance.targets]
        self.bit = {t: i for i, t in enumerate(self.targets)}
        self.T = len(self.targets)
        self.layers: dict[tuple[int, int], FloatArray] = {}
        # The instance's own model (its scenarios, if any); edges indexed in the same order.
        self.blocking = blocking or blocking_model(instance)

    def closure(self, included: int) -> FloatArray:
        d = self.det.copy()
        for i, (u, v, cost, _, _) in enumerate(self.edges):
            if included >> i & 1:
                d[u, v] = d[v, u] = min(d[u, v], cost)
        for m in range(self.n):  # Floyd-Warshall
            np.minimum(d, d[:, m, None] + d[None, m, :], out=d)
        return d

    def target_mask(self, node: int) -> int:
        return 1 << self.bit[node] if node in self.bit else 0

    def layer(self, open_mask: int, blocked_mask: int) -> FloatArray:
        """Values V[S, node] of every visited set and node under one information vector."""
        key = (open_mask, blocked_mask)
        if key in self.layers:
            return self.layers[key]
        known = self.closure(open_mask)
        optimistic = self.closure(((1 << self.k) - 1) & ~blocked_mask)
        reachable = sum(
            1 << i for i, t in enumerate(self.targets) if np.isfinite(optimistic[self.start, t])
        )
        ambiguous = [i for i in range(self.k) if not (open_mask | blocked_mask) >> i & 1]
        children = {
            i: (
                self.layer(open_mask | 1 << i, blocked_mask),
                self.layer(open_mask, blocked_mask | 1 << i),
            )
            for i in ambiguous
        }
        n_sets = 1 << self.T
        values = np.full((n_sets, self.n), np.inf)
        masks = np.arange(n_sets)
        popcount = np.array([bin(s).count("1") for s in masks])
        for size in range(self.T, -1, -1):
            group = masks[popcount == size]
            exits = np.full((len(group), self.n), np.inf)
            # Terminal: at the start with every reachable target visited.
            done = (reachable & ~group) == 0
            exits[done, self.start] = 0.0
            for i in ambiguous:
                u, v, cost, blocked_cost, _ = self.edges[i]
                p = self.blocking.p_blocked(i, open_mask, blocked_mask)
                opened, closed = children[i]
                for here, there in ((u, v), (v, u)):
                    arrive = group | self.target_mask(there)
                    value = (1 - p) * (cost + opened[arrive, there]) + p * (
                        blocked_cost + closed[group, here]
                    )
                    exits[:, here] = np.minimum(exits[:, here], value)
            # Standing on an unvisited target visits it.
            for t in self.targets:
                bit = self.target_mask(t)
                fresh = (group & bit) == 0
                exits[fresh, t] = values[group[fresh] | bit, t]
            values[group] = np.min(known[None, :, :] + exits[:, None, :], axis=2)
        self.layers[key] = values
        return values

    def value(
        self,
        current: NodeId | None = None,
        visited: list[NodeId] | None = None,
        known: dict[frozenset[NodeId], bool] | None = None,
    ) -> float:
        """Optimal expected cost-to-go from the start or from a mid-mission state."""
        index = {node_id: i for i, node_id in enumerate(self.ids)}
        open_mask = blocked_mask = 0
        for i, (u, v, *_rest) in enumerate(self.edges):
            state = (known or {}).get(frozenset((self.ids[u], self.ids[v])))
            if state is True:
                open_mask |= 1 << i
            elif state is False:
                blocked_mask |= 1 << i
        here = self.start if current is None else index[current]
        seen = self.target_mask(here)
        for node in visited or []:
            seen |= self.target_mask(index[node])
        return float(self.layer(open_mask, blocked_mask)[seen, here])


def exhaustive_expected_cost(
    instance: Instance,
    *,
    current: NodeId | None = None,
    visited: list[NodeId] | None = None,
    known: dict[frozenset[NodeId], bool] | None = None,
    blocking: BlockingModel | None = None,
) -> float:
    """Optimal expected cost-to-go by exhaustive DP, from the start or a mid-mission state."""
    return ExhaustiveDP(instance, blocking).value(current, visited, known)
