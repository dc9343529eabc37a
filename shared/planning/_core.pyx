# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False, nonecheck=False
# distutils: language = c++
"""The compiled PCCTP-AO* search: `aostar.py`'s algorithm and `heuristic.py`'s lookups in C++.

`shared.planning.compiled` prepares every input from the same `Problem` and `ClairvoyantBound`
the Python search uses (the deterministic metric, the heuristic's tables) and wraps this
module behind the interface of `AOStar`. What runs here, per state, is what the Python
reference does:

- the known metric of an open mask: the deterministic all-pairs metric with the open edges
  inserted in increasing index order by the same relaxation as `Metric.with_edge` (same
  sums, same tie rules), so distances, next hops and the targets passed on the way match;
- the macro-actions and their outcomes of `model.py` (`legal_actions`, `goto_outcome`,
  `attempt_outcomes`, `finish_cost`);
- the clairvoyant bound of `ClairvoyantBound.family`, summed over the partial worlds
  consistent with what the state knows;
- best-first expansion, tips of the best partial policy, and revision deepest first.

Only the independent blocking model is compiled; `compiled.py` says when it applies.
"""

from libc.math cimport INFINITY, fabs
from libc.stdint cimport int32_t, int64_t, uint32_t, uint64_t
from libcpp.pair cimport pair
from libcpp.queue cimport priority_queue
from libcpp.unordered_map cimport unordered_map
from libcpp.vector cimport vector
from cython.operator cimport dereference as deref

import numpy as np


cdef uint64_t EMPTY = 0xFFFFFFFFFFFFFFFFULL
"""A free slot of the state table: no state packs to it (an edge is never open and blocked)."""


cdef struct Node:
    int32_t pos
    uint32_t visited
    uint32_t open
    uint32_t blocked
    int32_t level
    double h
    double f
    bint solved
    bint expanded
    int32_t first_edge
    int32_t n_edges
    int32_t best
    int32_t parents  # head of this node's list in `_parent_next` (-1: none)


cdef struct Edge:
    int32_t kind  # 0 goto, 1 attempt, 2 finish
    int32_t a  # goto: position; attempt: edge
    int32_t b  # attempt: side
    double travel
    double p
    double c_open
    double c_blocked
    int32_t open_child
    int32_t closed_child


cdef inline int popcount(uint64_t x) nogil:
    cdef int c = 0
    while x:
        x &= x - 1
        c += 1
    return c


cdef inline int lowest_bit(uint64_t x) nogil:
    cdef int i = 0
    while not (x >> i) & 1:
        i += 1
    return i


cdef class Search:
    """One search over one problem from one root state (see `compiled.CompiledAOStar`)."""

    # The problem.
    cdef int n, P, T, k, home, S
    cdef uint32_t all_edges
    cdef vector[int32_t] positions, target_pos, stop_pos, edge_u, edge_v, pos_target_bit
    cdef vector[int32_t] edge_pos_a, edge_pos_b
    cdef vector[double] edge_cost, edge_blocked_cost, p_block
    cdef vector[double] det_full
    cdef vector[int32_t] det_hop
    cdef vector[int32_t] node_target_bit
    # Reachability when ambiguous edges count as open, per blocked mask (`Problem.required`).
    cdef int n_comp, home_comp
    cdef vector[int32_t] comp_of_target, edge_comp_a, edge_comp_b
    cdef unordered_map[uint32_t, uint32_t] hopeful_cache
    # Known metrics per open mask: position distances, targets passed, targets reachable.
    cdef unordered_map[uint32_t, int32_t] metric_of
    cdef vector[double] m_dist  # (metrics, P, P)
    cdef vector[uint32_t] m_passed  # (metrics, P, P)
    cdef vector[uint32_t] m_reach
    cdef vector[vector[double]] m_tour  # Held-Karp over stops, filled on first `Finish`
    cdef size_t tour_bytes
    # The heuristic.
    cdef int J, W, M, R
    cdef vector[int32_t] cond, j_of_edge
    cdef vector[double] prior
    cdef vector[uint32_t] sure_t, hopeful_t, region_targets, region_border
    cdef vector[int32_t] stop_of
    cdef bint has_regions
    cdef double[:, :, ::1] table, proof, leg, via
    # Columns: from a position that is not a stop, the plain and tolled bound of every
    # (world, mask), built once the position has been looked up about as often as that.
    cdef vector[vector[double]] column
    cdef vector[int64_t] column_uses
    cdef size_t column_entries
    # The search graph.
    cdef vector[Node] nodes
    cdef vector[Edge] edges
    cdef vector[int32_t] parent_node, parent_next
    # States to nodes: open addressing on a power-of-two table (EMPTY marks a free slot).
    cdef vector[uint64_t] slot_key
    cdef vector[int32_t] slot_node
    cdef uint64_t slot_mask
    cdef vector[int32_t] stamp
    cdef vector[char] queued, fresh
    cdef int32_t epoch
    cdef int32_t root
    cdef public long expanded

    def __init__(self, dict problem, dict bound, tuple root):
        cdef int i, j
        self.n = problem["n"]
        self.P = problem["P"]
        self.T = problem["T"]
        self.k = problem["k"]
        self.S = self.T + 1
        self.home = problem["home"]
        self.all_edges = (1 << self.k) - 1
        self.positions = problem["positions"]
        self.target_pos = problem["target_pos"]
        self.stop_pos = problem["stop_pos"]
        self.edge_u = problem["edge_u"]
        self.edge_v = problem["edge_v"]
        self.edge_pos_a = problem["edge_pos_a"]
        self.edge_pos_b = problem["edge_pos_b"]
        self.edge_cost = problem["edge_cost"]
        self.edge_blocked_cost = problem["edge_blocked_cost"]
        self.p_block = problem["p_block"]
        self.det_full = np.ascontiguousarray(problem["det_full"], dtype=np.float64).ravel()
        self.det_hop = np.ascontiguousarray(problem["det_hop"], dtype=np.int32).ravel()
        self.node_target_bit = problem["node_target_bit"]
        self.pos_target_bit.resize(self.P)
        for i in range(self.P):
            self.pos_target_bit[i] = self.node_target_bit[self.positions[i]]
        self.n_comp = problem["n_comp"]
        self.home_comp = problem["home_comp"]
        self.comp_of_target = problem["comp_of_target"]
        self.edge_comp_a = problem["edge_comp_a"]
        self.edge_comp_b = problem["edge_comp_b"]
        self.tour_bytes = 0

        self.cond = bound["conditioned"]
        self.J = len(self.cond)
        self.W = 1 << self.J
        self.j_of_edge.assign(self.k, -1)
        for j in range(self.J):
            self.j_of_edge[self.cond[j]] = j
        # Prior probability of each partial world; conditioning on what a state knows
        # renormalises over the consistent worlds, as `IndependentBlocking` does.
        self.prior.assign(self.W, 1.0)
        cdef int w
        cdef double p
        for w in range(self.W):
            for j in range(self.J):
                p = self.p_block[self.cond[j]]
                self.prior[w] *= (1.0 - p) if (w >> j) & 1 else p
        self.sure_t = bound["sure_targets"]
        self.hopeful_t = bound["hopeful_targets"]
        self.R = bound["region_targets"].shape[1]
        self.region_targets = np.ascontiguousarray(bound["region_targets"]).ravel()
        self.region_border = np.ascontiguousarray(bound["region_border"]).ravel()
        self.has_regions = bound["has_regions"]
        self.stop_of = bound["stop_of"]
        self.table = bound["table"]
        self.proof = bound["proof_table"]
        self.leg = bound["leg"]
        self.via = bound["via"]
        self.M = self.table.shape[1]
        self.column.resize(self.P)
        self.column_uses.assign(self.P, 0)
        self.column_entries = 0

        self.epoch = 0
        self.expanded = 0
        self.slot_key.assign(1 << 12, EMPTY)
        self.slot_node.assign(1 << 12, -1)
        self.slot_mask = (1 << 12) - 1
        pos, visited, open_mask, blocked_mask = root
        self.root = self._node(pos, visited, open_mask, blocked_mask)

    # -- the problem -------------------------------------------------------------------------

    cdef uint32_t required(self, uint32_t visited, uint32_t blocked):
        """Unvisited targets reachable when every edge not known blocked counts as open."""
        cdef unordered_map[uint32_t, uint32_t].iterator found = self.hopeful_cache.find(blocked)
        cdef uint32_t hopeful
        if found != self.hopeful_cache.end():
            return deref(found).second & ~visited
        cdef vector[char] reached
        reached.assign(self.n_comp, 0)
        reached[self.home_comp] = 1
        cdef uint32_t included = self.all_edges & ~blocked
        cdef bint grew = True
        cdef int e, a, b, i
        while grew:
            grew = False
            for e in range(self.k):
                if not (included >> e) & 1:
                    continue
                a, b = self.edge_comp_a[e], self.edge_comp_b[e]
                if reached[a] != reached[b]:
                    reached[a] = reached[b] = 1
                    grew = True
        hopeful = 0
        for i in range(self.T):
            if reached[self.comp_of_target[i]]:
                hopeful |= 1u << i
        self.hopeful_cache[blocked] = hopeful
        return hopeful & ~visited

    cdef int32_t metric(self, uint32_t open_mask):
        """Index of the known metric of an open mask, computed on first use."""
        cdef unordered_map[uint32_t, int32_t].iterator found = self.metric_of.find(open_mask)
        if found != self.metric_of.end():
            return deref(found).second
        cdef int n = self.n, P = self.P
        cdef vector[double] d = self.det_full
        cdef vector[int32_t] hop = self.det_hop
        cdef vector[double] col_a, col_b, row_a, row_b
        cdef vector[int32_t] toward_a, toward_b
        col_a.resize(n)
        col_b.resize(n)
        row_a.resize(n)
        row_b.resize(n)
        toward_a.resize(n)
        toward_b.resize(n)
        cdef int e, a, b, i, j
        cdef double c, old, via_ab, via_ba
        cdef bint use_ab, use_ba
        for e in range(self.k):
            if not (open_mask >> e) & 1:
                continue
            # `Metric.with_edge`: every pair relaxed through the new edge, both ways.
            a, b, c = self.edge_u[e], self.edge_v[e], self.edge_cost[e]
            for i in range(n):
                col_a[i] = d[i * n + a]
                col_b[i] = d[i * n + b]
                row_a[i] = d[a * n + i]
                row_b[i] = d[b * n + i]
                toward_a[i] = hop[i * n + a]
                toward_b[i] = hop[i * n + b]
            toward_a[a] = b
            toward_b[b] = a
            for i in range(n):
                for j in range(n):
                    old = d[i * n + j]
                    via_ab = col_a[i] + c + row_b[j]
                    via_ba = col_b[i] + c + row_a[j]
                    use_ab = via_ab < old
                    use_ba = via_ba < (via_ab if use_ab else old)
                    if use_ba:
                        hop[i * n + j] = toward_b[i]
                    elif use_ab:
                        hop[i * n + j] = toward_a[i]
                    d[i * n + j] = min(old, min(via_ab, via_ba))
        cdef int32_t m = <int32_t> self.m_reach.size()
        cdef size_t base = <size_t> m * P * P
        self.m_dist.resize(base + P * P)
        self.m_passed.resize(base + P * P)
        cdef int x, y, here, to, bit
        cdef uint32_t passed
        for x in range(P):
            for y in range(P):
                here, to = self.positions[x], self.positions[y]
                self.m_dist[base + x * P + y] = d[here * n + to]
                passed = 0
                if d[here * n + to] < INFINITY:
                    while True:
                        bit = self.node_target_bit[here]
                        if bit >= 0:
                            passed |= 1u << bit
                        if here == to:
                            break
                        here = hop[here * n + to]
                self.m_passed[base + x * P + y] = passed
        cdef uint32_t reach = 0
        cdef int start = self.positions[self.home]
        for i in range(self.T):
            if d[start * n + self.positions[self.target_pos[i]]] < INFINITY:
                reach |= 1u << i
        self.m_reach.push_back(reach)
        self.m_tour.push_back(vector[double]())
        self.metric_of[open_mask] = m
        return m

    cdef inline double dist(self, int32_t m, int x, int y):
        return self.m_dist[<size_t> m * self.P * self.P + x * self.P + y]

    cdef double tour(self, int32_t m, int pos, uint32_t mask):
        """`Metric.tour`: the cheapest walk from `pos` through `mask` to the start."""
        cdef int S = self.S, s, i
        cdef uint32_t M = 1u << self.T
        cdef uint32_t rest, sub
        cdef double best, value
        if self.m_tour[m].size() == 0:
            if self.tour_bytes > (<size_t> 1 << 30):  # keep the cache within 1 GiB
                for i in range(<int> self.m_tour.size()):
                    self.m_tour[i].clear()
                    self.m_tour[i].shrink_to_fit()
                self.tour_bytes = 0
            self.m_tour[m].assign(<size_t> M * S, INFINITY)
            self.tour_bytes += <size_t> M * S * sizeof(double)
            for s in range(S):
                self.m_tour[m][s] = self.dist(m, self.stop_pos[s], self.stop_pos[0])
            for sub in range(1, M):
                for s in range(S):
                    best = INFINITY
                    rest = sub
                    while rest:
                        i = lowest_bit(rest)
                        rest &= rest - 1
                        value = (
                            self.dist(m, self.stop_pos[s], self.stop_pos[i + 1])
                            + self.m_tour[m][(sub ^ (1u << i)) * S + i + 1]
                        )
                        if value < best:
                            best = value
                    self.m_tour[m][sub * S + s] = best
        if mask == 0:
            return self.dist(m, pos, self.stop_pos[0])
        best = INFINITY
        rest = mask
        while rest:
            i = lowest_bit(rest)
            rest &= rest - 1
            value = (
                self.dist(m, pos, self.stop_pos[i + 1])
                + self.m_tour[m][(mask ^ (1u << i)) * S + i + 1]
            )
            if value < best:
                best = value
        return best

    # -- the heuristic -----------------------------------------------------------------------

    cdef inline void lookup(self, int pos, int w, uint32_t mask, double* plain, double* tolled):
        """Plain and tolled clairvoyant bounds from `pos` through `mask` in world `w`."""
        cdef int s = self.stop_of[pos], i
        cdef uint32_t rest, sub
        cdef double l, v, tp, pl, tl
        if s >= 0:
            plain[0] = self.table[w, mask, s]
            tolled[0] = self.proof[w, mask, s]
            return
        if mask == 0:
            plain[0] = self.leg[w, pos, 0]
            tolled[0] = self.via[w, pos, 0]
            return
        pl = tl = INFINITY
        sub = mask
        while sub:
            i = lowest_bit(sub)
            sub &= sub - 1
            rest = mask ^ (1u << i)
            l = self.leg[w, pos, i + 1]
            v = self.via[w, pos, i + 1]
            tp = self.table[w, rest, i + 1]
            pl = min(pl, l + tp)
            tl = min(tl, min(l + self.proof[w, rest, i + 1], v + tp))
        plain[0] = pl
        tolled[0] = tl

    cdef double* column_of(self, int pos, int64_t lookups):
        """The column of a non-stop position once it pays for itself, else NULL."""
        if self.stop_of[pos] >= 0:
            return NULL
        if self.column[pos].size() > 0:
            return self.column[pos].data()
        self.column_uses[pos] += lookups
        cdef size_t WM = <size_t> self.W * self.M
        # A column costs a first-leg lookup per (world, mask); it pays once about as many
        # lookups were made there. At most 2**25 entries (256 MiB) in all.
        if 16 * self.column_uses[pos] < <int64_t> WM or self.column_entries + 2 * WM > (1 << 25):
            return NULL
        self.column[pos].resize(2 * WM)
        self.column_entries += 2 * WM
        cdef double* col = self.column[pos].data()
        cdef int w
        cdef uint32_t mask
        for w in range(self.W):
            for mask in range(<uint32_t> self.M):
                self.lookup(pos, w, mask, &col[<size_t> w * self.M + mask],
                            &col[WM + <size_t> w * self.M + mask])
        return col

    cdef double border_toll(self, int w, uint32_t required, uint32_t ambiguous):
        """`ClairvoyantBound.border_tolls` in one world."""
        cdef uint32_t border = 0
        cdef int r, e
        cdef size_t at = <size_t> w * self.R
        for r in range(self.R):
            if self.region_targets[at + r] & required:
                border |= self.region_border[at + r]
        border &= ambiguous
        cdef double total = 0.0, biggest = 0.0, c
        while border:
            e = lowest_bit(border)
            border &= border - 1
            c = self.edge_blocked_cost[e]
            total += c
            biggest = max(biggest, c)
        return total - biggest

    cdef double bound(self, int pos, uint32_t visited, uint32_t open_mask,
                      uint32_t blocked_mask, uint32_t required):
        """`ClairvoyantBound.__call__`: the expected clairvoyant cost-to-go of one state."""
        cdef uint32_t fixed = 0, free = 0, sub, mask, uncertain, ambiguous
        cdef int j, e, w
        for j in range(self.J):
            e = self.cond[j]
            if (open_mask >> e) & 1:
                fixed |= 1u << j
            elif not (blocked_mask >> e) & 1:
                free |= 1u << j
        ambiguous = self.all_edges & ~(open_mask | blocked_mask)
        cdef double total_p = 0.0, total = 0.0, pw, plain, tolled, everything, unused, choice
        cdef bint proof
        cdef double* col = self.column_of(pos, 1 << popcount(free))
        cdef size_t WM = <size_t> self.W * self.M
        sub = 0
        while True:
            w = fixed | sub
            pw = self.prior[w]
            if pw > 0.0:
                mask = self.sure_t[w] & ~visited
                if col != NULL:
                    plain = col[<size_t> w * self.M + mask]
                    tolled = col[WM + <size_t> w * self.M + mask]
                else:
                    self.lookup(pos, w, mask, &plain, &tolled)
                proof = (required & ~self.hopeful_t[w]) != 0
                uncertain = required & self.hopeful_t[w] & ~self.sure_t[w]
                if proof:
                    choice = tolled
                    if self.has_regions:
                        choice += self.border_toll(w, required, ambiguous)
                elif uncertain:
                    # Visit them all, or learn that one is cut off (a blocked attempt).
                    if col != NULL:
                        everything = col[<size_t> w * self.M + (mask | uncertain)]
                    else:
                        self.lookup(pos, w, mask | uncertain, &everything, &unused)
                    choice = min(everything, tolled)
                else:
                    choice = plain
                total_p += pw
                total += pw * choice
            sub = (sub - free) & free
            if sub == 0:
                break
        return total / total_p

    # -- the search graph --------------------------------------------------------------------

    cdef inline uint64_t key(self, int pos, uint32_t visited, uint32_t open_mask,
                             uint32_t blocked_mask):
        return (
            (<uint64_t> pos) | (<uint64_t> visited << 8) | (<uint64_t> open_mask << 24)
            | (<uint64_t> blocked_mask << 44)
        )

    cdef int32_t _node(self, int pos, uint32_t visited, uint32_t open_mask,
                       uint32_t blocked_mask):
        """The node of a state, created (with its heuristic value) when new."""
        cdef uint64_t key = self.key(pos, visited, open_mask, blocked_mask)
        cdef uint64_t slot = self.find_slot(key)
        if self.slot_key[slot] == key:
            return self.slot_node[slot]
        cdef Node node
        node.pos = pos
        node.visited = visited
        node.open = open_mask
        node.blocked = blocked_mask
        node.level = popcount(visited) + popcount(open_mask) + popcount(blocked_mask)
        node.first_edge = 0
        node.n_edges = 0
        node.best = -1
        node.parents = -1
        cdef uint32_t need = self.required(visited, blocked_mask)
        if need == 0 and pos == self.home:  # the mission is over
            node.h = node.f = 0.0
            node.solved = node.expanded = True
        else:
            node.h = node.f = self.bound(pos, visited, open_mask, blocked_mask, need)
            node.solved = node.expanded = False
        cdef int32_t at = <int32_t> self.nodes.size()
        self.nodes.push_back(node)
        self.stamp.push_back(0)
        self.queued.push_back(0)
        self.fresh.push_back(0)
        self.slot_key[slot] = key
        self.slot_node[slot] = at
        if 2 * self.nodes.size() > self.slot_key.size():
            self.grow_slots()
        return at

    cdef inline uint64_t find_slot(self, uint64_t key):
        """The slot holding `key`, or the free slot where it would go."""
        cdef uint64_t h = key
        # splitmix64's finaliser spreads the packed fields over every bit.
        h = (h ^ (h >> 30)) * 0xbf58476d1ce4e5b9ULL
        h = (h ^ (h >> 27)) * 0x94d049bb133111ebULL
        h = (h ^ (h >> 31)) & self.slot_mask
        while self.slot_key[h] != key and self.slot_key[h] != EMPTY:
            h = (h + 1) & self.slot_mask
        return h

    cdef void grow_slots(self):
        cdef vector[uint64_t] keys = self.slot_key
        cdef vector[int32_t] values = self.slot_node
        cdef size_t size = 2 * keys.size(), i
        cdef uint64_t slot
        self.slot_key.assign(size, EMPTY)
        self.slot_node.assign(size, -1)
        self.slot_mask = size - 1
        for i in range(keys.size()):
            if keys[i] != EMPTY:
                slot = self.find_slot(keys[i])
                self.slot_key[slot] = keys[i]
                self.slot_node[slot] = values[i]

    cdef void _link(self, int32_t child, int32_t parent):
        self.parent_node.push_back(parent)
        self.parent_next.push_back(self.nodes[child].parents)
        self.nodes[child].parents = <int32_t> self.parent_node.size() - 1

    cdef void _expand(self, int32_t at):
        """`AOStar._expand` with `model.legal_actions` and the outcomes of each action."""
        cdef Node node = self.nodes[at]
        cdef int32_t m = self.metric(node.open)
        cdef size_t row = <size_t> m * self.P * self.P + node.pos * self.P
        cdef uint32_t required = self.required(node.visited, node.blocked)
        cdef uint32_t reach = self.m_reach[m]
        cdef uint32_t ambiguous = self.all_edges & ~(node.open | node.blocked)
        cdef uint32_t rest, bit, visited, arrived
        cdef int e, ea, eb, i, side, here, there, tb
        cdef bint a_known, b_known, any_attempt = False
        cdef Edge edge
        cdef int32_t first = <int32_t> self.edges.size()
        rest = ambiguous
        while rest:
            e = lowest_bit(rest)
            rest &= rest - 1
            ea = self.edge_pos_a[e]
            eb = self.edge_pos_b[e]
            a_known = self.m_dist[row + ea] < INFINITY
            b_known = self.m_dist[row + eb] < INFINITY
            if a_known and b_known and self.dist(m, ea, eb) <= self.edge_cost[e]:
                continue  # joins nothing new and is no shorter: trying it can only cost
            for side in range(2):
                if not (a_known if side == 0 else b_known):
                    continue
                here, there = (ea, eb) if side == 0 else (eb, ea)
                any_attempt = True
                bit = 1u << e
                visited = node.visited | self.m_passed[row + here]
                tb = self.pos_target_bit[there]
                arrived = visited | ((1u << tb) if tb >= 0 else 0)
                edge.kind = 1
                edge.a = e
                edge.b = side
                edge.travel = self.m_dist[row + here]
                edge.p = self.p_block[e]
                edge.c_open = self.edge_cost[e]
                edge.c_blocked = self.edge_blocked_cost[e]
                edge.open_child = self._node(there, arrived, node.open | bit, node.blocked)
                edge.closed_child = self._node(here, visited, node.open, node.blocked | bit)
                self.edges.push_back(edge)
        if any_attempt:
            rest = required & reach
            while rest:
                i = lowest_bit(rest)
                rest &= rest - 1
                here = self.target_pos[i]
                edge.kind = 0
                edge.a = here
                edge.b = 0
                edge.travel = self.m_dist[row + here]
                edge.p = edge.c_open = edge.c_blocked = 0.0
                edge.open_child = self._node(
                    here, node.visited | self.m_passed[row + here], node.open, node.blocked
                )
                edge.closed_child = -1
                self.edges.push_back(edge)
        if not (required & ~reach):
            edge.kind = 2
            edge.a = edge.b = 0
            edge.travel = self.tour(m, node.pos, required)
            edge.p = edge.c_open = edge.c_blocked = 0.0
            edge.open_child = edge.closed_child = -1
            self.edges.push_back(edge)
        cdef int32_t last = <int32_t> self.edges.size()
        cdef int32_t x
        for x in range(first, last):
            if self.edges[x].open_child >= 0:
                self._link(self.edges[x].open_child, at)
            if self.edges[x].closed_child >= 0:
                self._link(self.edges[x].closed_child, at)
        self.nodes[at].first_edge = first
        self.nodes[at].n_edges = last - first
        self.nodes[at].expanded = True
        self.expanded += 1

    cdef inline double value(self, Edge* edge):
        if edge.kind == 0:
            return edge.travel + self.nodes[edge.open_child].f
        if edge.kind == 1:
            return (
                edge.travel
                + (1 - edge.p) * (edge.c_open + self.nodes[edge.open_child].f)
                + edge.p * (edge.c_blocked + self.nodes[edge.closed_child].f)
            )
        return edge.travel

    cdef inline bint edge_solved(self, Edge* edge):
        if edge.kind == 0:
            return self.nodes[edge.open_child].solved
        if edge.kind == 1:
            return self.nodes[edge.open_child].solved and self.nodes[edge.closed_child].solved
        return True

    cdef bint _update(self, int32_t at):
        """`AOStar._update`: back up a node's value; True when its value or status changed."""
        cdef Node* node = &self.nodes[at]
        cdef int32_t best = -1, x
        cdef double best_value = INFINITY, value, tol
        cdef bint best_solved = False
        cdef Edge* edge
        for x in range(node.first_edge, node.first_edge + node.n_edges):
            edge = &self.edges[x]
            value = self.value(edge)
            tol = 1e-12 * max(1.0, fabs(best_value)) if best_value < INFINITY else 0.0
            if value < best_value - tol:
                best, best_value, best_solved = x, value, self.edge_solved(edge)
            elif not best_solved and value <= best_value + tol and self.edge_solved(edge):
                # Among equal values prefer a finished branch: the search ends sooner.
                best, best_value, best_solved = x, value, True
        node = &self.nodes[at]
        node.best = best
        cdef double new_f = best_value if best_solved else max(best_value, node.h)
        cdef bint changed = new_f != node.f or best_solved != node.solved
        node.f = new_f
        node.solved = best_solved
        return changed

    cdef void _revise(self, vector[int32_t]& starts):
        """Propagate changes from freshly expanded nodes to every ancestor, deepest first."""
        cdef priority_queue[pair[int32_t, int32_t]] queue
        cdef int32_t at, parent, link
        cdef bint propagate
        for at in starts:
            queue.push(pair[int32_t, int32_t](self.nodes[at].level, at))
            self.queued[at] = self.fresh[at] = 1
        while not queue.empty():
            at = queue.top().second
            queue.pop()
            self.queued[at] = 0
            propagate = self._update(at) or self.fresh[at]
            self.fresh[at] = 0
            if propagate:
                link = self.nodes[at].parents
                while link >= 0:
                    parent = self.parent_node[link]
                    if not self.queued[parent]:
                        self.queued[parent] = 1
                        queue.push(pair[int32_t, int32_t](self.nodes[parent].level, parent))
                    link = self.parent_next[link]

    cdef void _select_tips(self, int limit, vector[int32_t]& tips):
        """Unexpanded states of the current best partial policy, most probable first."""
        cdef vector[int32_t] stack
        cdef int32_t at
        cdef Edge* edge
        self.epoch += 1
        stack.push_back(self.root)
        while stack.size() > 0 and <int> tips.size() < limit:
            at = stack.back()
            stack.pop_back()
            if self.nodes[at].solved or self.stamp[at] == self.epoch:
                continue
            self.stamp[at] = self.epoch
            if not self.nodes[at].expanded:
                tips.push_back(at)
                continue
            edge = &self.edges[self.nodes[at].best]
            if edge.kind == 0:
                stack.push_back(edge.open_child)
            elif edge.kind == 1:
                # Push the likelier outcome last so that it is refined first.
                if edge.p > 0.5:
                    stack.push_back(edge.open_child)
                    stack.push_back(edge.closed_child)
                else:
                    stack.push_back(edge.closed_child)
                    stack.push_back(edge.open_child)

    # -- the Python interface ----------------------------------------------------------------

    def run(self, clock, double deadline, long max_expansions, int tips_per_iteration):
        """Search until the root is solved (True) or the budget runs out (False).

        `deadline` is a `clock()` reading (inf: none); `max_expansions` < 0: no limit.
        """
        cdef vector[int32_t] tips
        cdef int32_t tip
        while not self.nodes[self.root].solved:
            if deadline < INFINITY and clock() >= deadline:
                return False
            if max_expansions >= 0 and self.expanded >= max_expansions:
                return False
            tips.clear()
            self._select_tips(tips_per_iteration, tips)
            for tip in tips:
                self._expand(tip)
            self._revise(tips)
        return True

    @property
    def lower_bound(self):
        return self.nodes[self.root].f

    @property
    def node_count(self):
        return self.nodes.size()

    def best(self, int pos, uint32_t visited, uint32_t open_mask, uint32_t blocked_mask):
        """The best action of an expanded state: (kind, a, b), or None off the search graph."""
        cdef uint64_t key = self.key(pos, visited, open_mask, blocked_mask)
        cdef uint64_t slot = self.find_slot(key)
        if self.slot_key[slot] != key:
            return None
        cdef Node* node = &self.nodes[self.slot_node[slot]]
        if not node.expanded or node.best < 0:
            return None
        cdef Edge* edge = &self.edges[node.best]
        return (edge.kind, edge.a, edge.b)

    def heuristic(self, int pos, uint32_t visited, uint32_t open_mask, uint32_t blocked_mask):
        """The bound of one state, for checking against `ClairvoyantBound`."""
        return self.bound(
            pos, visited, open_mask, blocked_mask, self.required(visited, blocked_mask)
        )


# -- Held-Karp tables ----------------------------------------------------------------------------


def held_karp(const double[:, :, ::1] dist, const int64_t[::1] target_pos, int home):
    """`tsp.held_karp_table` for (W, P, P) metrics: F[w, mask, p], the cheapest walk from `p`
    through every target of `mask` to `home`. The same sums and minima, so the same values;
    the inner loop runs over positions, contiguous, so that it vectorises."""
    cdef int W = dist.shape[0], P = dist.shape[1], T = target_pos.shape[0]
    cdef uint32_t M = 1u << T
    table = np.empty((W, M, P), dtype=np.float64)
    # to_target[w, i, p]: from position p to target i.
    to_target_a = np.ascontiguousarray(np.asarray(dist)[:, :, np.asarray(target_pos)].transpose(0, 2, 1))
    cdef const double[:, :, ::1] to_target = to_target_a
    cdef double[:, :, ::1] F = table
    cdef int w, p
    with nogil:
        for w in range(W):
            for p in range(P):
                F[w, 0, p] = dist[w, p, home]
            _held_karp_rows(&F[w, 0, 0], &to_target[w, 0, 0] if T else NULL,
                            &target_pos[0] if T else NULL, T, P)
    return table


cdef void _held_karp_rows(double* F, const double* to_target, const int64_t* target_pos, int T,
                          int P) noexcept nogil:
    """One world's Held-Karp rows for every non-empty mask, row 0 (straight home) given:
    F[mask, p] = min over targets i of the mask of to_target[i, p] + F[mask - i, target i]."""
    cdef uint32_t M = 1u << T, mask, rest
    cdef int i, p
    cdef double tail
    cdef double* row
    cdef const double* leg
    for mask in range(1, M):
        row = &F[<size_t> mask * P]
        for p in range(P):
            row[p] = INFINITY
        rest = mask
        while rest:
            i = lowest_bit(rest)
            rest &= rest - 1
            # Arrive at target i, then finish the rest of the mask from there.
            tail = F[<size_t> (mask ^ (1u << i)) * P + target_pos[i]]
            leg = &to_target[<size_t> i * P]
            for p in range(P):
                row[p] = min(row[p], leg[p] + tail)


def toll_table(const double[:, :, ::1] table, const double[:, :, ::1] leg,
               const double[:, :, ::1] via):
    """`heuristic._toll_table`: Held-Karp over stops with one toll stop on one of the legs."""
    cdef int W = table.shape[0], S = table.shape[2], T = S - 1
    cdef uint32_t M = 1u << T, mask, rest, sub
    out = np.empty((W, M, S), dtype=np.float64)
    # Transposed legs, [w, to, from], so that the inner loop runs over contiguous stops.
    leg_t_a = np.ascontiguousarray(np.asarray(leg).transpose(0, 2, 1))
    via_t_a = np.ascontiguousarray(np.asarray(via).transpose(0, 2, 1))
    cdef const double[:, :, ::1] leg_t = leg_t_a
    cdef const double[:, :, ::1] via_t = via_t_a
    cdef double[:, :, ::1] F = out
    cdef int w, s, i
    cdef double later_tail, now_tail
    cdef double* row
    cdef const double* to_leg
    cdef const double* to_via
    with nogil:
        for w in range(W):
            for s in range(S):
                F[w, 0, s] = via[w, s, 0]
            for mask in range(1, M):
                row = &F[w, mask, 0]
                for s in range(S):
                    row[s] = INFINITY
                sub = mask
                while sub:
                    i = lowest_bit(sub)
                    sub &= sub - 1
                    rest = mask ^ (1u << i)
                    # Toll later in the tour, or on the leg to this target.
                    later_tail = F[w, rest, i + 1]
                    now_tail = table[w, rest, i + 1]
                    to_leg = &leg_t[w, i + 1, 0]
                    to_via = &via_t[w, i + 1, 0]
                    for s in range(S):
                        row[s] = min(row[s], min(to_leg[s] + later_tail, to_via[s] + now_tail))
    return out


def insert_edges(const double[:, :, ::1] dist, const int64_t[:, ::1] ends,
                 const double[::1] costs, const unsigned char[:, ::1] active):
    """`heuristic.insert_edges`: undirected edges added to (W, P, P) metric closures, edge `j`
    in world `w` when `active[w, j]`, relaxing every pair through it (the same sums)."""
    cdef int W = dist.shape[0], P = dist.shape[1], K = ends.shape[0]
    out = np.array(dist, dtype=np.float64, copy=True, order="C")
    cdef double[:, :, ::1] d = out
    cdef vector[double] col_a, col_b, row_a, row_b
    col_a.resize(P)
    col_b.resize(P)
    row_a.resize(P)
    row_b.resize(P)
    cdef int w, j, a, b, x, y
    cdef double c
    with nogil:
        for w in range(W):
            for j in range(K):
                if not active[w, j]:
                    continue
                a, b, c = ends[j, 0], ends[j, 1], costs[j]
                for x in range(P):
                    col_a[x] = d[w, x, a]
                    col_b[x] = d[w, x, b]
                    row_a[x] = d[w, a, x]
                    row_b[x] = d[w, b, x]
                for x in range(P):
                    for y in range(P):
                        d[w, x, y] = min(
                            d[w, x, y], min(col_a[x] + c + row_b[y], col_b[x] + c + row_a[y])
                        )
    return out


cdef void _spread(int seed, const int64_t[::1] ends_a, const int64_t[::1] ends_b,
                  vector[char]& usable, vector[char]& reached) noexcept nogil:
    """Mark every component joined to `seed` over the usable edges (undirected)."""
    cdef int e
    cdef bint grew = True
    reached[seed] = 1
    while grew:
        grew = False
        for e in range(<int> usable.size()):
            if usable[e] and reached[ends_a[e]] != reached[ends_b[e]]:
                reached[ends_a[e]] = reached[ends_b[e]] = 1
                grew = True


def border_regions(int n_comp, const int64_t[::1] ends_a, const int64_t[::1] ends_b, int home,
                   const int64_t[::1] target_comp, const unsigned char[:, ::1] open_in,
                   const unsigned char[::1] conditioned, int max_regions):
    """`ClairvoyantBound._border_regions`' per-world loop: (region_targets, region_border),
    each (W, max_regions), over deterministic components joined by stochastic edges."""
    cdef int W = open_in.shape[0], K = ends_a.shape[0], T = target_comp.shape[0]
    targets_out = np.zeros((W, max_regions), dtype=np.int64)
    border_out = np.zeros((W, max_regions), dtype=np.int64)
    cdef int64_t[:, ::1] region_targets = targets_out
    cdef int64_t[:, ::1] region_border = border_out
    cdef vector[char] usable, hopeful, sure, region
    usable.resize(K)
    cdef vector[int] region_of
    cdef int w, e, c, r, i, a, b
    cdef int64_t tmask, border
    with nogil:
        for w in range(W):
            hopeful.assign(n_comp, 0)
            sure.assign(n_comp, 0)
            for e in range(K):
                usable[e] = open_in[w, e]
            _spread(home, ends_a, ends_b, usable, hopeful)
            for e in range(K):
                usable[e] = open_in[w, e] and conditioned[e]
            _spread(home, ends_a, ends_b, usable, sure)
            # Edges with neither end in hopeful water join the regions beyond it.
            for e in range(K):
                usable[e] = not hopeful[ends_a[e]] and not hopeful[ends_b[e]]
            region_of.assign(n_comp, -1)
            r = 0
            for c in range(n_comp):
                if hopeful[c] or region_of[c] >= 0:
                    continue
                region.assign(n_comp, 0)
                _spread(c, ends_a, ends_b, usable, region)
                for i in range(n_comp):
                    if region[i]:
                        region_of[i] = r
                if r < max_regions:
                    tmask = 0
                    for i in range(T):
                        if region[target_comp[i]]:
                            tmask |= (<int64_t> 1) << i
                    border = 0
                    for e in range(K):
                        a, b = ends_a[e], ends_b[e]
                        if (region[a] and sure[b]) or (region[b] and sure[a]):
                            border |= (<int64_t> 1) << e
                    region_targets[w, r] = tmask
                    region_border[w, r] = border
                r += 1
    return targets_out, border_out


# -- the clairvoyant bound's tables ---------------------------------------------------------------


cdef inline void _relax(double* d, int P, int a, int b, double c, double* col_a, double* col_b,
                        double* row_a, double* row_b) noexcept nogil:
    """Insert the undirected edge a-b of cost c into the (P, P) metric closure `d`, relaxing
    every pair through it: `insert_edges`' sums, in its order."""
    cdef int x, y
    for x in range(P):
        col_a[x] = d[x * P + a]
        col_b[x] = d[x * P + b]
        row_a[x] = d[a * P + x]
        row_b[x] = d[b * P + x]
    for x in range(P):
        for y in range(P):
            d[x * P + y] = min(d[x * P + y], min(col_a[x] + c + row_b[y], col_b[x] + c + row_a[y]))


cdef void _insert_world(double* d, int P, const int64_t[:, ::1] ends, const double[::1] costs,
                        const unsigned char* active, double* col_a, double* col_b,
                        double* row_a, double* row_b) noexcept nogil:
    """`insert_edges` for one (P, P) metric, in place: the active edges in index order."""
    cdef int j
    for j in range(ends.shape[0]):
        if active[j]:
            _relax(d, P, ends[j, 0], ends[j, 1], costs[j], col_a, col_b, row_a, row_b)


cdef double _stop_tour(const double* dist, int S, uint32_t mask, double* F,
                       double* to_target, const int64_t* stops) noexcept nogil:
    """Held-Karp over S stops (0 = home, 1.. = targets, `stops` = 1..S-1) of one (S, S)
    metric: the cheapest walk from home through the targets of `mask` and back."""
    cdef int i, s
    for i in range(S - 1):
        for s in range(S):
            to_target[i * S + s] = dist[s * S + i + 1]
    for s in range(S):
        F[s] = dist[s * S]
    _held_karp_rows(F, to_target, stops, S - 1, S)
    return F[mask * S]


def tour_changes(const double[:, ::1] det, const int64_t[:, ::1] ends, const double[::1] costs,
                 const double[::1] p_block, const int64_t[::1] stop_pos):
    """`ClairvoyantBound._impact`'s tour changes: per edge, how much flipping it moves the
    clairvoyant tour, from every edge open and from every edge in its likelier state."""
    cdef int P = det.shape[0], K = ends.shape[0], S = stop_pos.shape[0], T = S - 1
    cdef int R = 2 * K + 2, r, e, i, s, t
    cdef vector[unsigned char] active
    cdef vector[double] d, stop_d, F, to_target, tours, col_a, col_b, row_a, row_b
    cdef vector[int64_t] stops
    for i in range(1, S):
        stops.push_back(i)
    stops.push_back(0)  # never read: keeps data() valid with no targets
    active.resize(K)
    d.resize(P * P)
    stop_d.resize(S * S)
    F.resize((<size_t> 1 << T) * S)
    to_target.resize(max(1, T * S))
    tours.resize(R)
    col_a.resize(P)
    col_b.resize(P)
    row_a.resize(P)
    row_b.resize(P)
    cdef uint32_t reach
    out = np.empty(K, dtype=np.float64)
    cdef double[::1] change = out
    with nogil:
        for r in range(R):
            # Rows: every edge open, each one flipped from it, the likelier states, each
            # one flipped from those.
            for e in range(K):
                if r == 0:
                    active[e] = 1
                elif r <= K:
                    active[e] = e != r - 1
                else:
                    active[e] = p_block[e] < 0.5
                    if r > K + 1 and e == r - K - 2:
                        active[e] = not active[e]
            for i in range(P * P):
                d[i] = det[i // P, i % P]
            _insert_world(d.data(), P, ends, costs, active.data(), col_a.data(), col_b.data(),
                          row_a.data(), row_b.data())
            reach = 0
            for t in range(T):
                if d[stop_pos[0] * P + stop_pos[t + 1]] < INFINITY:
                    reach |= 1u << t
            for s in range(S):
                for t in range(S):
                    stop_d[s * S + t] = d[stop_pos[s] * P + stop_pos[t]]
            tours[r] = _stop_tour(stop_d.data(), S, reach, F.data(), to_target.data(),
                                  stops.data())
        for e in range(K):
            change[e] = max(fabs(tours[1 + e] - tours[0]), fabs(tours[K + 2 + e] - tours[K + 1]))
    return out


cdef struct _Tables:
    # The inputs.
    int P, K, S, T
    const int64_t* ends  # (K, 2) positions
    const double* costs
    const double* blocked_costs
    const int* j_of  # the edge's bit in a partial world, -1 when unconditioned
    const int64_t* stop_pos
    # Scratch: the metric after each edge (K + 1 of them, the first the deterministic one).
    double* stack
    double* toll
    char* reached
    double* col_a
    double* col_b
    double* row_a
    double* row_b
    # The outputs, per world.
    unsigned char* open_in  # (W, K)
    int64_t* sure
    int64_t* hopeful
    double* leg  # (W, P, S)
    double* via


cdef void _world_tables(_Tables* t, int edge, int w) noexcept nogil:
    """Grow the partial worlds' metrics edge by edge, in index order, so that worlds sharing
    the outcomes of the first edges share those insertions; at the last edge, fill world w."""
    cdef int P = t.P, PP = P * P, j = -1 if edge == t.K else t.j_of[edge], i
    cdef double* here = t.stack + <size_t> edge * PP
    cdef double* below = here + PP
    if edge < t.K:
        # Blocked (a conditioned edge's 0 bit): the metric as it is.
        if j >= 0:
            for i in range(PP):
                below[i] = here[i]
            _world_tables(t, edge + 1, w)
        # Open: every unconditioned edge, and a conditioned edge's 1 bit.
        for i in range(PP):
            below[i] = here[i]
        _relax(below, P, t.ends[2 * edge], t.ends[2 * edge + 1], t.costs[edge], t.col_a,
               t.col_b, t.row_a, t.row_b)
        _world_tables(t, edge + 1, w if j < 0 else w | (1 << j))
        return
    _fill_world(t, here, w)


cdef void _fill_world(_Tables* t, const double* m, int w) noexcept nogil:
    """World w's row of every table, from its metric `m`."""
    cdef int P = t.P, S = t.S, K = t.K, e, i, x, s, a, end, start = t.stop_pos[0]
    cdef const double* det = t.stack
    cdef unsigned char* open_in = t.open_in + <size_t> w * K
    cdef double* leg = t.leg + <size_t> w * P * S
    cdef double* via = t.via + <size_t> w * P * S
    cdef bint grew = True
    cdef double tolled
    for e in range(K):
        open_in[e] = t.j_of[e] < 0 or (w >> t.j_of[e]) & 1
    # Sure: reachable over deterministic water and the open conditioned edges. Edge ends are
    # positions, so the positions joined to the start in the deterministic metric spread
    # over those edges until nothing grows.
    for x in range(P):
        t.reached[x] = det[start * P + x] < INFINITY
    while grew:
        grew = False
        for e in range(K):
            if t.j_of[e] < 0 or not open_in[e]:
                continue
            a = t.ends[2 * e]
            end = t.ends[2 * e + 1]
            if t.reached[a] == t.reached[end]:
                continue
            if t.reached[a]:
                a = end
            for x in range(P):
                if det[a * P + x] < INFINITY:
                    t.reached[x] = 1
            grew = True
    t.sure[w] = 0
    t.hopeful[w] = 0
    for i in range(S - 1):
        if t.reached[t.stop_pos[i + 1]]:
            t.sure[w] |= (<int64_t> 1) << i
        if m[start * P + t.stop_pos[i + 1]] < INFINITY:
            t.hopeful[w] |= (<int64_t> 1) << i
    # toll[a]: the cheapest blocked attempt that can start at position a (any edge but a
    # conditioned one open in this world).
    for x in range(P):
        t.toll[x] = INFINITY
    for e in range(K):
        if t.j_of[e] >= 0 and open_in[e]:
            continue
        for end in range(2):
            a = t.ends[2 * e + end]
            t.toll[a] = min(t.toll[a], t.blocked_costs[e])
    for x in range(P):
        for s in range(S):
            leg[x * S + s] = m[x * P + t.stop_pos[s]]
            via[x * S + s] = INFINITY
    for a in range(P):
        if t.toll[a] == INFINITY:
            continue
        for x in range(P):
            for s in range(S):
                tolled = t.toll[a] + m[a * P + t.stop_pos[s]]
                via[x * S + s] = min(via[x * S + s], m[x * P + a] + tolled)


def bound_tables(const double[:, ::1] det, const int64_t[:, ::1] ends, const double[::1] costs,
                 const double[::1] blocked_costs, const int64_t[::1] conditioned,
                 const int64_t[::1] stop_pos):
    """`ClairvoyantBound._reference_tables` over the 2**J partial worlds of the conditioned
    edges, the same sums in the same order: (open_in, sure, hopeful, leg, via).

    Worlds are grown edge by edge, so those that agree on the first edges share their
    insertions, and no world's (P, P) metric is kept once its rows are written. The
    Held-Karp tables over the legs are `held_karp` and `toll_table`.
    """
    cdef int P = det.shape[0], K = ends.shape[0], S = stop_pos.shape[0]
    cdef int J = conditioned.shape[0], W = 1 << J, i, j
    cdef vector[int] j_of
    j_of.assign(K, -1)
    for j in range(J):
        j_of[conditioned[j]] = j
    open_a = np.ones((W, K), dtype=np.uint8)
    sure_a = np.zeros(W, dtype=np.int64)
    hopeful_a = np.zeros(W, dtype=np.int64)
    leg_a = np.empty((W, P, S), dtype=np.float64)
    via_a = np.empty((W, P, S), dtype=np.float64)
    cdef unsigned char[:, ::1] open_in = open_a
    cdef int64_t[::1] sure = sure_a, hopeful = hopeful_a
    cdef double[:, :, ::1] leg = leg_a, via = via_a
    cdef vector[double] stack, toll, col_a, col_b, row_a, row_b
    cdef vector[char] reached
    stack.resize(<size_t> (K + 1) * P * P)
    for i in range(P * P):
        stack[i] = det[i // P, i % P]
    toll.resize(P)
    reached.resize(P)
    col_a.resize(P)
    col_b.resize(P)
    row_a.resize(P)
    row_b.resize(P)
    cdef _Tables t
    t.P, t.K, t.S, t.T = P, K, S, S - 1
    t.ends = &ends[0, 0] if K else NULL
    t.costs = &costs[0] if K else NULL
    t.blocked_costs = &blocked_costs[0] if K else NULL
    t.j_of = j_of.data()
    t.stop_pos = &stop_pos[0]
    t.stack = stack.data()
    t.toll = toll.data()
    t.reached = reached.data()
    t.col_a, t.col_b, t.row_a, t.row_b = col_a.data(), col_b.data(), row_a.data(), row_b.data()
    t.open_in = &open_in[0, 0] if K else NULL
    t.sure = &sure[0]
    t.hopeful = &hopeful[0]
    t.leg = &leg[0, 0, 0]
    t.via = &via[0, 0, 0]
    with nogil:
        _world_tables(&t, 0, 0)
    return open_a, sure_a, hopeful_a, leg_a, via_a


# -- the deterministic graph ---------------------------------------------------------------------


def all_pairs(const double[:, ::1] dense):
    """Shortest paths between every pair of nodes of an undirected graph given as a dense
    cost matrix (`inf` where no edge): (full, hop, component, n_components).

    `full[i, j]` is the distance and `hop[i, j]` the next node from `i` towards `j` (`i` on
    the diagonal, -1 when unreachable): the parent of `i` in the shortest-path tree grown
    from `j` by Dijkstra, a predecessor replaced only by a strictly shorter way. Components
    are labelled in order of their lowest node, as `scipy.sparse.csgraph` labels them.
    """
    cdef int n = dense.shape[0], i, j, u, v
    full_a = np.full((n, n), np.inf)
    hop_a = np.full((n, n), -1, dtype=np.int64)
    label_a = np.full(n, -1, dtype=np.int64)
    cdef double[:, ::1] full = full_a
    cdef int64_t[:, ::1] hop = hop_a
    cdef int64_t[::1] label = label_a
    cdef vector[vector[pair[int, double]]] adjacency
    adjacency.resize(n)
    for i in range(n):
        for j in range(n):
            if i != j and dense[i, j] < INFINITY:
                adjacency[i].push_back(pair[int, double](j, dense[i, j]))
    cdef priority_queue[pair[double, int]] heap  # a max-heap: keys are negated
    cdef pair[double, int] top
    cdef vector[char] done
    cdef double d
    cdef int n_comp = 0
    with nogil:
        for j in range(n):
            done.assign(n, 0)
            full[j, j] = 0.0
            hop[j, j] = j
            heap.push(pair[double, int](-0.0, j))
            while not heap.empty():
                top = heap.top()
                heap.pop()
                u = top.second
                if done[u]:
                    continue
                done[u] = 1
                for i in range(<int> adjacency[u].size()):
                    v = adjacency[u][i].first
                    d = full[j, u] + adjacency[u][i].second
                    if d < full[j, v]:
                        full[j, v] = d
                        hop[v, j] = u  # from v, the way towards j starts at u
                        heap.push(pair[double, int](-d, v))
            if label[j] < 0:
                for i in range(n):
                    if full[j, i] < INFINITY:
                        label[i] = n_comp
                n_comp += 1
    return full_a, hop_a, label_a, n_comp
