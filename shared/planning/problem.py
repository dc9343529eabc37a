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

import numpy as np
import numpy.typing as npt
from scipy.sparse import csr_array
from scipy.sparse.csgraph import connected_components, csgraph_from_dense, dijkstra

from shared.errors import LimitError
from shared.planning.blocking import BlockingModel, IndependentBlocking, blocking_model
from shared.planning.instance import Instance, NodeId
from shared.planning.native import core
from shared.planning.tsp import held_karp_table, tour_cost, tour_order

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

MAX_STOCHASTIC_EDGES = 20
"""Solver limit: stochastic edges are bits of the information vector (3**k states)."""
MAX_TARGETS = 15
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


@dataclass
class Metric:
    """All-pairs shortest paths in a graph with a given set of stochastic edges included.

    `full[i, j]` is the distance between nodes and `hop[i, j]` the next node on the way from
    `i` to `j` (-1 when unreachable).
    """

    problem: Problem
    included: int
    full: FloatArray  # (n, n)
    hop: npt.NDArray[np.int64]  # (n, n)
    _paths: dict[tuple[int, int], tuple[list[int], int]] = field(default_factory=dict)

    @cached_property
    def dist(self) -> FloatArray:
        """(P, n): from each position to each node."""
        return np.ascontiguousarray(self.full[self.problem.positions])

    @cached_property
    def pos_dist(self) -> FloatArray:
        """(P, P) distances between positions."""
        return np.ascontiguousarray(self.dist[:, self.problem.positions])

    @cached_property
    def reach_targets(self) -> int:
        """Mask of the targets reachable from the start."""
        row = self.full[self.problem.start]
        mask = 0
        for i, node in enumerate(self.problem.targets):
            if np.isfinite(row[node]):
                mask |= 1 << i
        return mask

    @cached_property
    def tour_table(self) -> FloatArray:
        """Held-Karp over stops (0 = start, 1 + i = target i): walk through a mask home."""
        stops = self.problem.stop_pos
        return held_karp_table(
            self.pos_dist[np.ix_(stops, stops)], np.arange(1, len(stops), dtype=np.int64), 0
        )

    def tour(self, pos: int, mask: int) -> float:
        """Cheapest walk from position `pos` through the targets of `mask` to the start."""
        return tour_cost(self.tour_table, self.pos_dist[pos, self.problem.stop_pos], mask)

    def tour_route(self, pos: int, mask: int) -> list[int]:
        """Target order (indices) of that walk."""
        stops = self.problem.stop_pos
        return tour_order(
            self.tour_table, self.pos_dist[pos, stops], self.pos_dist[np.ix_(stops, stops)], mask
        )

    def with_edge(self, edge: int) -> Metric:
        """This metric with one more stochastic edge, relaxing every pair through it."""
        e = self.problem.stochastic[edge]
        a, b, c = e.u, e.v, e.cost
        d, hop = self.full, self.hop
        via_ab = d[:, a, None] + c + d[None, b, :]  # i -> a -> b -> j
        via_ba = d[:, b, None] + c + d[None, a, :]  # i -> b -> a -> j
        toward_a = hop[:, a].copy()
        toward_a[a] = b
        toward_b = hop[:, b].copy()
        toward_b[b] = a
        use_ab = via_ab < d
        use_ba = via_ba < np.where(use_ab, via_ab, d)
        new_hop = np.where(use_ba, toward_b[:, None], np.where(use_ab, toward_a[:, None], hop))
        new_d = np.minimum(d, np.minimum(via_ab, via_ba))
        return Metric(self.problem, self.included | 1 << edge, new_d, new_hop)

    def path(self, from_pos: int, to_node: int) -> tuple[list[int], int]:
        """Node path from position `from_pos` to node `to_node` and the mask of targets on it."""
        key = (from_pos, to_node)
        cached = self._paths.get(key)
        if cached is not None:
            return cached
        here = self.problem.positions[from_pos]
        if not np.isfinite(self.full[here, to_node]):
            raise ValueError(f"node {to_node} is unreachable from position {from_pos}")
        path = [here]
        while here != to_node:
            here = int(self.hop[here, to_node])
            path.append(here)
        mask = self.problem.visited_mask(path)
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
        index = self.index
        self.stochastic: list[StochasticEdge] = []
        sure_u, sure_v, sure_cost = [], [], []
        for edge in instance.edges:
            u, v = index[edge.u], index[edge.v]
            if edge.p_block > 0:
                self.stochastic.append(
                    StochasticEdge(u, v, edge.cost, edge.attempt_cost_blocked, edge.p_block)
                )
            else:
                sure_u.append(u)
                sure_v.append(v)
                sure_cost.append(edge.cost)
        det[sure_u, sure_v] = sure_cost
        det[sure_v, sure_u] = sure_cost
        self.det_dense = det
        self.k = len(self.stochastic)
        self.all_edges = (1 << self.k) - 1
        self.blocking: BlockingModel = blocking or blocking_model(instance)

        if core is not None:
            # Dijkstra from every node in C++: the same distances, next hops and component
            # labels as scipy's (the tests check), without its per-call overhead.
            full, hop, labels, n_comp = core.all_pairs(det)
            self._det_paths: tuple[FloatArray, IntArray] | None = (full, hop)
        else:
            self._det_paths = None
            n_comp, labels = connected_components(self._det_graph(), directed=False)
        self.n_components = int(n_comp)
        """Connected components of the deterministic graph; `component[node]` labels them."""
        self.component = [int(c) for c in labels]
        self._edge_components = [
            (self.component[e.u], self.component[e.v]) for e in self.stochastic
        ]

        # Targets no world can reach are dropped at the outset (reported by the caller):
        # those outside the start's water even with every stochastic edge open.
        everywhere = self._reachable_components(self.all_edges)
        target_nodes = [self.index[t] for t in instance.targets]
        self.dropped_targets: list[NodeId] = [
            self.ids[t] for t in target_nodes if self.component[t] not in everywhere
        ]
        self.targets: list[int] = [t for t in target_nodes if self.component[t] in everywhere]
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
        self.stop_pos = np.array([self.pos_of[self.start], *self.target_pos], dtype=np.int64)
        self.edge_pos = np.array(
            [(self.pos_of[e.u], self.pos_of[e.v]) for e in self.stochastic], dtype=np.int64
        ).reshape(self.k, 2)
        self._metrics: dict[int, Metric] = {}
        self._hopeful: dict[int, int] = {}

    # -- graphs -------------------------------------------------------------------------------

    def _det_graph(self) -> csr_array:
        return csgraph_from_dense(self.det_dense, null_value=np.inf)

    def _deterministic_metric(self, *, compiled: bool = True) -> Metric:
        if compiled and self._det_paths is not None:
            full, hop = self._det_paths
            return Metric(self, 0, full, hop)
        full, pred = dijkstra(self._det_graph(), directed=False, return_predecessors=True)
        # In node j's shortest-path tree the parent of i is the next hop from i towards j.
        hop = pred.T.astype(np.int64)
        np.fill_diagonal(hop, np.arange(self.n))
        hop[~np.isfinite(full)] = -1
        return Metric(self, 0, full, hop)

    def metric(self, included: int) -> Metric:
        """Shortest paths using deterministic edges and the stochastic edges in `included`."""
        cached = self._metrics.get(included)
        if cached is None:
            if included == 0:
                cached = self._deterministic_metric()
            else:
                last = included.bit_length() - 1
                cached = self.metric(included & ~(1 << last)).with_edge(last)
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
            hopeful = self._hopeful[blocked_mask] = self._reachable_targets(
                self.all_edges & ~blocked_mask
            )
        return hopeful & ~visited

    def _reachable_targets(self, included: int) -> int:
        """Targets reachable from the start over deterministic and `included` edges."""
        reached = self._reachable_components(included)
        mask = 0
        for i, t in enumerate(self.targets):
            if self.component[t] in reached:
                mask |= 1 << i
        return mask

    def _reachable_components(self, included: int) -> set[int]:
        """Deterministic components joined to the start's over the `included` edges."""
        reached = {self.component[self.start]}
        grew = True
        while grew:
            grew = False
            for i in bits(included):
                a, b = self._edge_components[i]
                if (a in reached) != (b in reached):
                    reached |= {a, b}
                    grew = True
        return reached

    @cached_property
    def edge_at(self) -> dict[frozenset[int], tuple[int, float]]:
        """Edge between two nodes: (stochastic edge index or -1, cost)."""
        found: dict[frozenset[int], tuple[int, float]] = {}
        stochastic = 0
        for edge in self.instance.edges:
            pair = frozenset((self.index[edge.u], self.index[edge.v]))
            if edge.p_block > 0:
                found[pair] = (stochastic, edge.cost)
                stochastic += 1
            else:
                found[pair] = (-1, edge.cost)
        return found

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
