"""A validated instance compiled into arrays and bitmasks for the solvers.

Nodes become indices `0..n-1`. Stochastic edges become bits of an *information vector*: a pair
of masks `(open_mask, blocked_mask)`; an edge in neither is ambiguous. Targets become bits of a
*visited mask*. *Positions* are the nodes where a decision can start (start, targets, endpoints
of stochastic edges, the current node of a mid-mission state); shortest paths between positions
are computed once per information vector and cached.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Protocol

import numpy as np
import numpy.typing as npt
from scipy.sparse.csgraph import csgraph_from_dense, dijkstra

from shared.errors import LimitError
from shared.planning.instance import Instance, NodeId
from shared.planning.tsp import held_karp_table

__all__ = [
    "MAX_STOCHASTIC_EDGES",
    "MAX_TARGETS",
    "BlockingModel",
    "IndependentBlocking",
    "Metric",
    "Problem",
    "StochasticEdge",
    "bits",
]

MAX_STOCHASTIC_EDGES = 16
"""Solver limit: stochastic edges are bits of the information vector (3**k states)."""
MAX_TARGETS = 12
"""Solver limit: Held-Karp tables grow as 2**targets."""

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def bits(mask: int) -> Iterable[int]:
    """Indices of the set bits of `mask`, lowest first."""
    while mask:
        low = mask & -mask
        yield low.bit_length() - 1
        mask ^= low


@dataclass(frozen=True)
class StochasticEdge:
    """A stochastic edge between node indices `u` and `v`."""

    u: int
    v: int
    cost: float
    blocked_cost: float
    p_block: float


class BlockingModel(Protocol):
    """How likely each edge is blocked, given what is known.

    The search asks only through this interface, so that correlated blocking (wind or water
    level shared by several edges) can replace the independent model without changing it.
    """

    def p_blocked(self, edge: int, open_mask: int, blocked_mask: int) -> float:
        """Probability that ambiguous `edge` is blocked given the information vector."""
        ...

    def world_distribution(
        self, edges: IntArray, open_mask: int, blocked_mask: int
    ) -> tuple[IntArray, FloatArray]:
        """Joint outcomes of `edges` consistent with the information vector.

        Returns (world indices, probabilities): world index bit `j` set means `edges[j]` open.
        """
        ...


@dataclass(frozen=True)
class IndependentBlocking:
    """Every stochastic edge is blocked independently with its own `p_block`."""

    p_block: tuple[float, ...]

    def p_blocked(self, edge: int, open_mask: int, blocked_mask: int) -> float:
        return self.p_block[edge]

    def world_distribution(
        self, edges: IntArray, open_mask: int, blocked_mask: int
    ) -> tuple[IntArray, FloatArray]:
        worlds = np.arange(1 << len(edges), dtype=np.int64)
        probs = np.ones(len(worlds))
        keep = np.ones(len(worlds), dtype=bool)
        for j, edge in enumerate(edges):
            is_open = ((worlds >> j) & 1).astype(bool)
            if open_mask >> int(edge) & 1:
                keep &= is_open
            elif blocked_mask >> int(edge) & 1:
                keep &= ~is_open
            else:
                p = self.p_block[int(edge)]
                probs *= np.where(is_open, 1.0 - p, p)
        return worlds[keep], probs[keep]


@dataclass
class Metric:
    """Shortest paths from every position, in a graph with a given set of stochastic edges."""

    problem: Problem
    included: int
    dist: FloatArray  # (P, n): from each position to each node
    pred: npt.NDArray[np.int32]  # (P, n): predecessor on the shortest path from the position
    _paths: dict[tuple[int, int], tuple[list[int], int]] = field(default_factory=dict)

    @cached_property
    def pos_dist(self) -> FloatArray:
        """(P, P) distances between positions."""
        return np.ascontiguousarray(self.dist[:, self.problem.positions])

    @cached_property
    def reach_targets(self) -> int:
        """Mask of the targets reachable from the start."""
        row = self.dist[self.problem.pos_of[self.problem.start]]
        mask = 0
        for i, node in enumerate(self.problem.targets):
            if np.isfinite(row[node]):
                mask |= 1 << i
        return mask

    @cached_property
    def tour_table(self) -> FloatArray:
        """Held-Karp table: cheapest walk from a position through a target mask to the start."""
        p = self.problem
        return held_karp_table(self.pos_dist, p.target_pos, p.pos_of[p.start])

    def path(self, from_pos: int, to_node: int) -> tuple[list[int], int]:
        """Node path from position `from_pos` to node `to_node` and the mask of targets on it."""
        key = (from_pos, to_node)
        cached = self._paths.get(key)
        if cached is not None:
            return cached
        if not np.isfinite(self.dist[from_pos, to_node]):
            raise ValueError(f"node {to_node} is unreachable from position {from_pos}")
        source = self.problem.positions[from_pos]
        path = [to_node]
        while path[-1] != source:
            path.append(int(self.pred[from_pos, path[-1]]))
        path.reverse()
        mask = 0
        for node in path:
            bit = int(self.problem.target_bit[node])
            if bit >= 0:
                mask |= 1 << bit
        self._paths[key] = (path, mask)
        return path, mask


class Problem:
    """An instance compiled for the solvers: indices, masks, cached shortest paths."""

    def __init__(
        self,
        instance: Instance,
        *,
        extra_positions: Iterable[NodeId] = (),
        blocking: BlockingModel | None = None,
        check_limits: bool = True,
    ) -> None:
        self.instance = instance
        self.ids: list[NodeId] = [node.id for node in instance.nodes]
        self.index: dict[NodeId, int] = {node_id: i for i, node_id in enumerate(self.ids)}
        self.n = len(self.ids)
        self.start = self.index[instance.start]

        det = np.full((self.n, self.n), np.inf)
        np.fill_diagonal(det, 0.0)
        self.stochastic: list[StochasticEdge] = []
        self.edge_at: dict[frozenset[int], tuple[int, float]] = {}
        """Edge between two nodes: (stochastic edge index or -1, cost)."""
        for edge in instance.edges:
            u, v = self.index[edge.u], self.index[edge.v]
            if edge.stochastic:
                self.edge_at[frozenset((u, v))] = (len(self.stochastic), edge.cost)
                self.stochastic.append(
                    StochasticEdge(u, v, edge.cost, edge.attempt_cost_blocked, edge.p_block)
                )
            else:
                self.edge_at[frozenset((u, v))] = (-1, edge.cost)
                det[u, v] = det[v, u] = edge.cost
        self.det_dense = det
        self.k = len(self.stochastic)
        self.all_edges = (1 << self.k) - 1
        self.blocking: BlockingModel = blocking or IndependentBlocking(
            tuple(e.p_block for e in self.stochastic)
        )

        # Targets no world can reach are dropped at the outset (reported by the caller).
        everything = self._graph_dist([self.start], self.all_edges)[0]
        target_nodes = [self.index[t] for t in instance.targets]
        self.dropped_targets: list[NodeId] = [
            self.ids[t] for t in target_nodes if not np.isfinite(everything[t])
        ]
        self.targets: list[int] = [t for t in target_nodes if np.isfinite(everything[t])]
        self.T = len(self.targets)
        self.all_targets = (1 << self.T) - 1
        self.target_bit = np.full(self.n, -1, dtype=np.int64)
        for i, t in enumerate(self.targets):
            self.target_bit[t] = i

        if check_limits and self.k > MAX_STOCHASTIC_EDGES:
            raise LimitError(
                f"edges: {self.k} stochastic edges, more than the solver's limit of "
                f"{MAX_STOCHASTIC_EDGES}; merge or drop the least likely blockages "
                "(raise the pinch-point threshold when building the graph)"
            )
        if check_limits and self.T > MAX_TARGETS:
            raise LimitError(
                f"targets: {self.T} reachable targets, more than the solver's limit of "
                f"{MAX_TARGETS}; split the mission into several"
            )

        positions = [self.start, *self.targets]
        for e in self.stochastic:
            positions += [e.u, e.v]
        positions += [self.index[p] for p in extra_positions]
        self.positions: list[int] = list(dict.fromkeys(positions))
        self.pos_of: dict[int, int] = {node: i for i, node in enumerate(self.positions)}
        self.P = len(self.positions)
        self.target_pos = np.array([self.pos_of[t] for t in self.targets], dtype=np.int64)
        self.edge_pos = np.array(
            [(self.pos_of[e.u], self.pos_of[e.v]) for e in self.stochastic], dtype=np.int64
        ).reshape(self.k, 2)
        self._metrics: dict[int, Metric] = {}
        self._hopeful: dict[int, int] = {}

    # -- graphs -------------------------------------------------------------------------------

    def _dense(self, included: int) -> FloatArray:
        dense = self.det_dense.copy()
        for i in bits(included):
            e = self.stochastic[i]
            dense[e.u, e.v] = dense[e.v, e.u] = min(dense[e.u, e.v], e.cost)
        return dense

    def _graph_dist(self, sources: list[int], included: int) -> FloatArray:
        graph = csgraph_from_dense(self._dense(included), null_value=np.inf)
        result: FloatArray = dijkstra(graph, directed=False, indices=sources)
        return result

    def metric(self, included: int) -> Metric:
        """Shortest paths using deterministic edges and the stochastic edges in `included`."""
        cached = self._metrics.get(included)
        if cached is None:
            graph = csgraph_from_dense(self._dense(included), null_value=np.inf)
            dist, pred = dijkstra(
                graph, directed=False, indices=self.positions, return_predecessors=True
            )
            cached = Metric(self, included, dist, pred)
            self._metrics[included] = cached
        return cached

    def known(self, open_mask: int) -> Metric:
        """The graph the robot can rely on: deterministic edges and edges found open."""
        return self.metric(open_mask)

    def optimistic(self, blocked_mask: int) -> Metric:
        """The graph where every edge not known blocked is open."""
        return self.metric(self.all_edges & ~blocked_mask)

    @cached_property
    def det_pos_dist(self) -> FloatArray:
        """(P, P) distances between positions over deterministic edges only."""
        return self.metric(0).pos_dist

    # -- information ---------------------------------------------------------------------------

    def required(self, visited: int, blocked_mask: int) -> int:
        """Targets still to visit: unvisited and reachable when ambiguous edges count as open."""
        hopeful = self._hopeful.get(blocked_mask)
        if hopeful is None:
            hopeful = self._hopeful[blocked_mask] = self.optimistic(blocked_mask).reach_targets
        return hopeful & ~visited

    def edge_label(self, edge: int) -> tuple[NodeId, NodeId]:
        e = self.stochastic[edge]
        return self.ids[e.u], self.ids[e.v]

    def edge_index(self, u: NodeId, v: NodeId) -> int:
        """Index of the stochastic edge between two node ids, or -1."""
        found = self.edge_at.get(frozenset((self.index[u], self.index[v])))
        return -1 if found is None else found[0]

    def visited_mask(self, nodes: Iterable[int]) -> int:
        mask = 0
        for node in nodes:
            bit = int(self.target_bit[node])
            if bit >= 0:
                mask |= 1 << bit
        return mask
