"""An admissible heuristic for PCCTP-AO*: the expected cost of a clairvoyant robot.

Fix the outcome of a set `J` of stochastic edges (a *partial world*). Whatever the remaining
edges turn out to be, any policy's walk in that world

- moves only over open edges, so it costs at least its length in the metric where the `J` edges
  take their outcome and every other edge is open (blocked attempts only add cost), and
- visits every unvisited target that is reachable over deterministic edges and the open `J`
  edges alone (such targets are reachable in every completion of the partial world) and ends at
  the start.

So the Held-Karp walk through those targets in that metric is a lower bound in every completion.

A clairvoyant robot simply skips a target it knows is cut off; a real one must *learn* it. If a
target still counted as reachable is cut off even when every unconditioned edge is open, then in
every completion the robot must attempt some edge that turns out blocked: it must stand at an
endpoint of an edge that can be blocked in this partial world (a blocked conditioned edge, or any
unconditioned one) and pay that edge's `blocked_cost`. The walk then also visits one such
endpoint, with the smallest blocked cost there as a toll; a second Held-Karp table with one
extra "visit any toll node" stop gives that bound.

The expectation of these per-world bounds over the partial worlds consistent with what is known
is a lower bound on the optimal expected cost-to-go: the heuristic never over-estimates. With `J`
= every edge and no tolls it is the privileged planner's expected cost; `J` is chosen as large as
the memory budget allows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt

from shared.planning.blocking import IndependentBlocking
from shared.planning.native import core
from shared.planning.problem import Problem
from shared.planning.tsp import held_karp_table, masks_by_popcount

__all__ = ["CHOICE_SHARE", "DEFAULT_TABLE_BUDGET", "ClairvoyantBound", "insert_edges"]

STACK_BUDGET = 1 << 21
"""Entries per table up to which all positions' columns are kept stacked."""
DEFAULT_TABLE_BUDGET = 1 << 24
"""Work units (world x mask x stop x target) spent building the tables: about 0.1 s."""

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def insert_edges(
    dist: FloatArray,
    ends: IntArray,
    costs: FloatArray,
    active: npt.NDArray[np.bool_],
    *,
    compiled: bool = True,
) -> FloatArray:
    """Add undirected edges to metric closures, one edge at a time, in every world at once.

    `dist` is (W, P, P); edge `j` joins positions `ends[j]` with cost `costs[j]` and exists in
    world `w` when `active[w, j]`. Inserting an edge into a closed metric and relaxing every pair
    through it keeps the metric closed, so the result is exact. The compiled core does it when
    it can (the same sums); `compiled=False` runs this NumPy reference.
    """
    if compiled and core is not None:
        inserted: FloatArray = core.insert_edges(
            np.ascontiguousarray(dist, dtype=np.float64),
            np.ascontiguousarray(ends, dtype=np.int64).reshape(-1, 2),
            np.ascontiguousarray(costs, dtype=np.float64),
            np.ascontiguousarray(active, dtype=np.uint8).reshape(len(dist), len(ends)),
        )
        return inserted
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


def _reference_tables(
    p: Problem, conditioned: IntArray, stops: IntArray
) -> tuple[npt.NDArray[np.bool_], IntArray, IntArray, FloatArray, FloatArray]:
    """The per-world tables in NumPy (the compiled core's `bound_tables` does the same
    sums): (open_in, sure, hopeful, leg, via).

    `open_in[w, e]`: edge e is open in the metric of partial world w (unconditioned ones
    are). `sure` and `hopeful` are the masks of targets reachable over deterministic and
    open conditioned edges only, and over every edge open in w. `leg[w, x, s]` goes from
    position x to stop s; `via[w, x, s]` is the same leg with a toll stop on it: the
    cheapest blocked attempt that can start at some position.
    """
    worlds = np.arange(1 << len(conditioned), dtype=np.int64)
    open_in = np.ones((len(worlds), p.k), dtype=bool)
    for jj, edge in enumerate(conditioned):
        open_in[:, edge] = ((worlds >> jj) & 1).astype(bool)
    ends = p.edge_pos
    costs = np.array([e.cost for e in p.stochastic], dtype=np.float64)
    base = np.broadcast_to(p.det_pos_dist, (len(worlds), p.P, p.P))
    metric = insert_edges(base, ends, costs, open_in, compiled=False)
    sure_open = np.zeros_like(open_in)
    sure_open[:, conditioned] = open_in[:, conditioned]
    pessimistic = insert_edges(base, ends, costs, sure_open, compiled=False)
    start_pos = p.pos_of[p.start]
    target_bits = 1 << np.arange(p.T, dtype=np.int64)
    sure = (np.isfinite(pessimistic[:, start_pos, p.target_pos]) * target_bits).sum(axis=1)
    hopeful = (np.isfinite(metric[:, start_pos, p.target_pos]) * target_bits).sum(axis=1)
    toll = np.full((len(worlds), p.P), np.inf)
    for edge, e in enumerate(p.stochastic):
        can_block = ~sure_open[:, edge]
        for end in p.edge_pos[edge]:
            toll[:, end] = np.where(
                can_block, np.minimum(toll[:, end], e.blocked_cost), toll[:, end]
            )
    leg = np.ascontiguousarray(metric[:, :, stops])
    via = np.full_like(leg, np.inf)
    for a in np.flatnonzero(np.isfinite(toll).any(axis=0)):
        detour = metric[:, :, a, None] + (toll[:, a, None] + metric[:, a, stops])[:, None, :]
        np.minimum(via, detour, out=via)
    return open_in, sure.astype(np.int64), hopeful.astype(np.int64), leg, via


def _world_tables(
    p: Problem, conditioned: IntArray, stops: IntArray, *, compiled: bool
) -> tuple[npt.NDArray[np.bool_], IntArray, IntArray, FloatArray, FloatArray]:
    """(open_in, sure, hopeful, leg, via) over the partial worlds of `conditioned`: from the
    compiled core's `bound_tables`, or from the NumPy reference (the same sums)."""
    if not compiled or core is None:
        return _reference_tables(p, conditioned, stops)
    open_in, sure, hopeful, leg, via = core.bound_tables(
        np.ascontiguousarray(p.det_pos_dist, dtype=np.float64),
        np.ascontiguousarray(p.edge_pos, dtype=np.int64).reshape(p.k, 2),
        np.array([e.cost for e in p.stochastic], dtype=np.float64),
        np.array([e.blocked_cost for e in p.stochastic], dtype=np.float64),
        conditioned,
        stops,
    )
    return open_in.astype(bool), sure, hopeful, leg, via


CHOICE_SHARE = 0.25
"""Of a bound's table work, the most that choosing its edges may spend (see
`_choose_conditioned`); past it the remaining edges are taken by impact."""


def _choose_conditioned(
    p: Problem, count: int, impact: FloatArray, stops: IntArray, *, share: float, compiled: bool
) -> IntArray:
    """The `count` edges to condition on, chosen one at a time for what they add to a
    cheap stand-in of the bound at the start: the expected minimum spanning tree over the
    start and the surely reachable targets of each partial world.

    Ranking by impact alone flips one edge with every other open, so it misses an edge whose
    alternative is another stochastic edge, or an edge that decides whether a whole region
    is surely reachable: on 15 targets x 20 edges, seed 0, the edge the greedy choice takes
    first raises the bound at the start from 5 807 m (the impact ranking's first) to 19 893 m.
    The choice costs a candidate's partial worlds' metrics, a small share of the Held-Karp
    tables it serves; it stops at `share` of them and takes the rest by impact. Ties
    go to impact, so a problem where no edge moves the stand-in keeps the impact ranking.
    """
    ranked = sorted(range(p.k), key=lambda e: -impact[e])
    chosen: list[int] = []
    if count < p.k:
        allowance = share * (1 << count) * _work_per_world(p)
        per_world = p.P * p.P * max(1, p.k) + len(stops) ** 2
        while len(chosen) < count:
            candidates = [e for e in ranked if e not in chosen]
            cost = len(candidates) * (2 << len(chosen)) * per_world
            if cost > allowance:
                break
            allowance -= cost
            spreads = [
                _sure_spread(p, np.array(sorted([*chosen, e]), dtype=np.int64), stops, compiled)
                for e in candidates
            ]
            chosen.append(candidates[int(np.argmax(spreads))])
    chosen += [e for e in ranked if e not in chosen][: count - len(chosen)]
    return np.array(sorted(chosen), dtype=np.int64)


def _sure_spread(p: Problem, edges: IntArray, stops: IntArray, compiled: bool) -> float:
    """The expected length of the minimum spanning tree over the start and the surely
    reachable targets, over the partial worlds of `edges` (a lower bound on each world's
    tour through them, and cheap), each world weighed by the problem's blocking model."""
    _, sure, _, leg, _ = _world_tables(p, edges, stops, compiled=compiled)
    worlds, probs = p.blocking.world_distribution(edges, 0, 0)  # nothing known: every world
    d = leg[worlds][:, stops, :]
    include = np.ones((len(worlds), len(stops)), dtype=bool)
    include[:, 1:] = ((sure[worlds, None] >> np.arange(p.T)) & 1).astype(bool)
    return float(probs @ _spanning_lengths(np.minimum(d, d.transpose(0, 2, 1)), include))


def _spanning_lengths(d: FloatArray, include: npt.NDArray[np.bool_]) -> FloatArray:
    """Prim's algorithm in every world at once: the minimum spanning tree's length over the
    stops `include[w]` marks (stop 0 always), in the symmetric metric `d[w]`."""
    n_worlds, n = include.shape
    rows = np.arange(n_worlds)
    done = ~include
    done[:, 0] = True
    nearest = d[:, 0, :].copy()
    total = np.zeros(n_worlds)
    for _ in range(n - 1):
        reach = np.where(done, np.inf, nearest)
        nxt = reach.argmin(axis=1)
        step = reach[rows, nxt]
        grow = np.isfinite(step)
        if not grow.any():
            break
        total[grow] += step[grow]
        done[rows[grow], nxt[grow]] = True
        np.minimum(nearest, np.where(grow[:, None], d[rows, nxt], np.inf), out=nearest)
    return total


@dataclass(frozen=True, slots=True)
class _Worlds:
    """The partial worlds consistent with one information vector, with their per-world data."""

    worlds: IntArray
    probs: FloatArray
    sure: IntArray
    hopeful: IntArray
    region_targets: IntArray
    region_border: IntArray


def _work_per_world(problem: Problem) -> int:
    """Held-Karp work for one partial world: masks x stops x targets."""
    return (1 << problem.T) * (problem.T + 1) * max(1, problem.T)


class ClairvoyantBound:
    """Expected clairvoyant cost-to-go over partial worlds of the most uncertain edges.

    Tables are kept over *stops* only (the start, then the targets); a state standing on any
    other position adds its first leg at lookup time.
    """

    @staticmethod
    def conditioned_count(problem: Problem, table_budget: int) -> int:
        """How many edges a bound with this budget conditions on (without building it)."""
        room = max(0, int(math.log2(max(1, table_budget // _work_per_world(problem)))))
        return min(problem.k, room)

    @staticmethod
    def work_units(problem: Problem, table_budget: int) -> int:
        """The work (world x mask x stop x target) that building such a bound takes: the
        budget is a ceiling, and a problem with few edges or targets uses far less of it."""
        count = ClairvoyantBound.conditioned_count(problem, table_budget)
        return (1 << count) * _work_per_world(problem)

    @staticmethod
    def table_bytes(problem: Problem, table_budget: int) -> int:
        """The memory such a bound's tables take: per partial world and stop, the plain and
        the tolled Held-Karp columns and the legs with and without a toll."""
        worlds = 1 << ClairvoyantBound.conditioned_count(problem, table_budget)
        return worlds * (problem.T + 1) * 2 * ((1 << problem.T) + problem.P) * 8

    def __init__(
        self,
        problem: Problem,
        *,
        table_budget: int = DEFAULT_TABLE_BUDGET,
        compiled: bool = True,
        impact: FloatArray | None = None,
        choice_share: float = 0.0,
    ) -> None:
        """`impact` is `edge_impact(problem)`, for a caller building several bounds of
        one problem (it costs 2k + 2 Held-Karp tables of its own). `choice_share` is the
        share of the tables' work that choosing the conditioned edges for the bound at the
        start may spend (`_choose_conditioned`; `CHOICE_SHARE` is the solver's); 0 takes
        the edges of highest impact."""
        self.problem = p = problem
        n_stops = p.T + 1
        compiled = compiled and core is not None
        if impact is None:
            impact = self.edge_impact(p, compiled=compiled)
        start_pos = p.pos_of[p.start]
        stops = np.array([start_pos, *p.target_pos], dtype=np.int64)
        count = self.conditioned_count(p, table_budget)
        self.conditioned = _choose_conditioned(
            p, count, impact, stops, share=choice_share, compiled=compiled
        )
        open_in, self.sure_targets, self.hopeful_targets, self.leg, via = _world_tables(
            p, self.conditioned, stops, compiled=compiled
        )
        target_bits = 1 << np.arange(p.T, dtype=np.int64)
        conditioned = np.zeros(p.k, dtype=bool)
        conditioned[self.conditioned] = True
        self.stop_of = np.full(p.P, -1, dtype=np.int64)
        self.stop_of[stops] = np.arange(n_stops)
        self.via = via
        stop_legs = np.ascontiguousarray(self.leg[:, stops, :])
        self.table = held_karp_table(stop_legs, np.arange(1, n_stops), 0, compiled=compiled)
        self.proof_table = _toll_table(
            self.table, stop_legs, np.ascontiguousarray(via[:, stops, :]), compiled=compiled
        )
        self._target_bits = target_bits
        self._worlds: dict[tuple[int, int], _Worlds] = {}
        self._cond_mask = sum(1 << int(e) for e in self.conditioned)
        self._columns: dict[int, tuple[FloatArray, FloatArray]] = {}
        self._uses: dict[int, int] = {}
        self._j_of_edge = {int(e): j for j, e in enumerate(self.conditioned)}
        self._independent = type(p.blocking) is IndependentBlocking
        n_worlds, n_masks, _ = self.table.shape
        # Small problems keep every position's column in one array, for one-gather lookups.
        self._stacked = p.P * n_worlds * n_masks <= STACK_BUDGET
        if self._stacked:
            self._stack = np.empty((2, p.P, n_worlds, n_masks))
            self._filled = np.zeros(p.P, dtype=bool)
        self._border_regions(open_in, conditioned, compiled=compiled)
        self._has_regions = bool(self.region_border.any())

    @cached_property
    def _by_stop(self) -> FloatArray:
        """(plain/tolled, stop, world, mask): each stop's column contiguous, for the Python
        search's lookups (the compiled one reads the tables as they are)."""
        return np.ascontiguousarray(np.stack([self.table, self.proof_table]).transpose(0, 3, 1, 2))

    @staticmethod
    def edge_impact(p: Problem, *, compiled: bool = True) -> FloatArray:
        """How much knowing each edge moves the clairvoyant tour: p (1 - p) |tour change|.

        Each edge is flipped in two reference worlds, every edge open and every edge in its
        likelier state (so that an edge whose alternatives are other stochastic edges still
        shows); the edges that move the tour most are the ones worth conditioning on. The
        compiled core's `tour_changes` does the same sums; `compiled=False` runs NumPy.
        """
        probs = np.array([e.p_block for e in p.stochastic], dtype=np.float64)
        costs = np.array([e.cost for e in p.stochastic], dtype=np.float64)
        start_pos = p.pos_of[p.start]
        stops = np.array([start_pos, *p.target_pos], dtype=np.int64)
        if compiled and core is not None:
            change: FloatArray = core.tour_changes(
                np.ascontiguousarray(p.det_pos_dist, dtype=np.float64),
                np.ascontiguousarray(p.edge_pos, dtype=np.int64).reshape(p.k, 2),
                costs,
                probs,
                stops,
            )
        else:
            likely = probs < 0.5
            flip = np.eye(p.k, dtype=bool)
            open_in = np.vstack([np.ones(p.k, bool), ~flip, likely, likely ^ flip])
            base = np.broadcast_to(p.det_pos_dist, (len(open_in), p.P, p.P))
            metric = insert_edges(base, p.edge_pos, costs, open_in, compiled=False)
            reach = np.isfinite(metric[:, start_pos, p.target_pos])
            masks = (reach * (1 << np.arange(p.T, dtype=np.int64))).sum(axis=1)
            table = held_karp_table(
                metric[:, stops][:, :, stops], np.arange(1, p.T + 1), 0, compiled=False
            )
            tours = table[np.arange(len(open_in)), masks, 0]
            change = np.maximum(
                np.abs(tours[1 : p.k + 1] - tours[0]), np.abs(tours[p.k + 2 :] - tours[p.k + 1])
            )
        entropy = probs * (1 - probs)
        # Ties (edges that change nothing here) fall back to the least predictable first.
        impact: FloatArray = entropy * change + 1e-9 * entropy
        return impact

    def _border_regions(
        self,
        open_in: npt.NDArray[np.bool_],
        conditioned: npt.NDArray[np.bool_],
        *,
        compiled: bool = True,
    ) -> None:
        """Per partial world: the cut-off regions and the border edges that must all be tried.

        Water that stays out of reach even with every unconditioned edge open splits into
        regions. The robot never stands in one, so it cannot try any edge inside it: to learn
        that a region's targets are out of reach it must try every border edge whose near end
        lies in water it surely reaches. Regions and borders are found on the graph of
        deterministic components joined by stochastic edges. The compiled core runs the loop
        over worlds when it can; `compiled=False` runs this Python reference.
        """
        p = self.problem
        n_comp, label = p.n_components, p.component
        ends = [(label[e.u], label[e.v]) for e in p.stochastic]
        home = label[p.start]
        target_comp = [label[t] for t in p.targets]
        max_regions = max(1, p.k)
        if compiled and core is not None:
            self.region_targets, self.region_border = core.border_regions(
                n_comp,
                np.array([a for a, _ in ends], dtype=np.int64),
                np.array([b for _, b in ends], dtype=np.int64),
                home,
                np.array(target_comp, dtype=np.int64),
                np.ascontiguousarray(open_in, dtype=np.uint8).reshape(len(open_in), p.k),
                np.ascontiguousarray(conditioned, dtype=np.uint8),
                max_regions,
            )
            return
        self.region_targets = np.zeros((len(open_in), max_regions), dtype=np.int64)
        self.region_border = np.zeros((len(open_in), max_regions), dtype=np.int64)

        def spread(seed: int, usable: list[int]) -> set[int]:
            reached, stack = {seed}, [seed]
            while stack:
                c = stack.pop()
                for e in usable:
                    a, b = ends[e]
                    for x, y in ((a, b), (b, a)):
                        if x == c and y not in reached:
                            reached.add(y)
                            stack.append(y)
            return reached

        for w in range(len(open_in)):
            hopeful = spread(home, [e for e in range(p.k) if open_in[w, e]])
            sure = spread(home, [e for e in range(p.k) if open_in[w, e] and conditioned[e]])
            outside = [
                e for e in range(p.k) if ends[e][0] not in hopeful and ends[e][1] not in hopeful
            ]
            regions: list[set[int]] = []
            for c in range(n_comp):
                if c not in hopeful and not any(c in r for r in regions):
                    regions.append(spread(c, outside))
            for r, region in enumerate(regions[:max_regions]):
                tmask = sum(1 << i for i, c in enumerate(target_comp) if c in region)
                border = 0
                for e, (a, b) in enumerate(ends):
                    if (a in region and b in sure) or (b in region and a in sure):
                        border |= 1 << e
                self.region_targets[w, r] = tmask
                self.region_border[w, r] = border

    @cached_property
    def _blocked_cost_tables(self) -> tuple[FloatArray, FloatArray]:
        """Sums and maxima of blocked costs over edge masks, by bytes of the mask (for the
        Python search's `border_tolls`)."""
        p = self.problem
        n_bytes = max(1, -(-p.k // 8))
        blocked = [e.blocked_cost for e in p.stochastic] + [0.0] * (8 * n_bytes - p.k)
        byte = np.arange(256)
        toll_sum = np.zeros((n_bytes, 256))
        toll_max = np.zeros((n_bytes, 256))
        for k in range(n_bytes):
            for bit in range(8):
                on = (byte >> bit) & 1 == 1
                cost = blocked[8 * k + bit]
                toll_sum[k, on] += cost
                toll_max[k, on] = np.maximum(toll_max[k, on], cost)
        return toll_sum, toll_max

    def border_tolls(
        self,
        region_targets: IntArray,
        region_border: IntArray,
        required: IntArray | int,
        ambiguous: IntArray | int,
    ) -> FloatArray:
        """Blocked costs the robot must still pay beyond its most expensive one, per world.

        `region_*` have a trailing region axis; `required` and `ambiguous` broadcast against
        the rest.
        """
        involved = (region_targets & np.asarray(required)[..., None]) != 0
        border = np.bitwise_or.reduce(np.where(involved, region_border, 0), axis=-1)
        border &= ambiguous
        total = np.zeros(border.shape)
        biggest = np.zeros(border.shape)
        toll_sum, toll_max = self._blocked_cost_tables
        for k in range(toll_sum.shape[0]):
            b = (border >> (8 * k)) & 0xFF
            total += toll_sum[k, b]
            biggest = np.maximum(biggest, toll_max[k, b])
        return total - biggest

    def _bundle(self, open_mask: int, blocked_mask: int) -> _Worlds:
        # With independent edges only what is known of the conditioned ones matters; with
        # correlated ones every observation moves their distribution.
        mask = self._cond_mask if self._independent else self.problem.all_edges
        key = (open_mask & mask, blocked_mask & mask)
        found = self._worlds.get(key)
        if found is None:
            worlds, probs = self.problem.blocking.world_distribution(self.conditioned, *key)
            found = _Worlds(
                worlds,
                probs,
                self.sure_targets[worlds],
                self.hopeful_targets[worlds],
                self.region_targets[worlds],
                self.region_border[worlds],
            )
            self._worlds[key] = found
        return found

    def _column(self, pos: int) -> tuple[FloatArray, FloatArray]:
        """Plain and tolled bounds (W, 2**T) from one position, computed on first use."""
        found = self._columns.get(pos)
        if found is not None:
            return found
        stop = int(self.stop_of[pos])
        if stop >= 0:
            found = (self._by_stop[0, stop], self._by_stop[1, stop])
        else:
            # First leg from a non-stop position to the first stop of the tour. Masks with
            # bit i set pair with the mask minus bit i: in a (hi, 2, lo) view of the mask
            # axis those are the [:, 1, :] and [:, 0, :] halves, so no gathers are needed.
            n_worlds, n_masks, _ = self.table.shape
            plain = np.full((n_worlds, n_masks), np.inf)
            tolled = np.full((n_worlds, n_masks), np.inf)
            plain[:, 0] = self.leg[:, pos, 0]
            tolled[:, 0] = self.via[:, pos, 0]
            for i in range(len(self._target_bits)):
                lo = 1 << i
                shape = (n_worlds, n_masks // (2 * lo), 2, lo)
                leg = self.leg[:, pos, i + 1, None, None]
                via = self.via[:, pos, i + 1, None, None]
                rest_plain = self._by_stop[0, i + 1].reshape(shape)[:, :, 0, :]
                rest_tolled = self._by_stop[1, i + 1].reshape(shape)[:, :, 0, :]
                p_view = plain.reshape(shape)[:, :, 1, :]
                t_view = tolled.reshape(shape)[:, :, 1, :]
                np.minimum(p_view, leg + rest_plain, out=p_view)
                np.minimum(t_view, np.minimum(leg + rest_tolled, via + rest_plain), out=t_view)
            found = (plain, tolled)
        self._columns[pos] = found
        return found

    def _lookup(self, pos: int, worlds: IntArray, masks: IntArray) -> tuple[FloatArray, FloatArray]:
        """Plain and tolled bounds from `pos` for (world, mask) pairs.

        A position used often gets its whole column computed once; until then each lookup
        adds the first leg itself, which is cheaper for the few states there.
        """
        column = self._columns.get(pos)
        if column is None and self.stop_of[pos] < 0:
            uses = self._uses.get(pos, 0) + 1
            self._uses[pos] = uses
            # A column costs about one element operation per (world, mask, target); a
            # first-leg lookup about as much as 40 000 of them in interpreter overhead.
            n_worlds, n_masks, n_stops = self.table.shape
            if n_worlds * n_masks * (n_stops - 1) > 40_000 * uses:
                return self._first_leg(pos, worlds, masks)
        plain_col, tolled_col = self._column(pos)
        return plain_col[worlds, masks], tolled_col[worlds, masks]

    def _first_leg(
        self, pos: int, worlds: IntArray, masks: IntArray
    ) -> tuple[FloatArray, FloatArray]:
        has = (masks[:, None] & self._target_bits[None, :]) != 0  # (n, T)
        rest = masks[:, None] & ~self._target_bits[None, :]
        cols = np.arange(1, len(self._target_bits) + 1)[None, :]
        w = worlds[:, None]
        leg = self.leg[w, pos, cols]
        via = self.via[w, pos, cols]
        plain_rest = self.table[w, rest, cols]
        plain = np.where(has, leg + plain_rest, np.inf).min(axis=1, initial=np.inf)
        tolled = np.where(
            has, np.minimum(leg + self.proof_table[w, rest, cols], via + plain_rest), np.inf
        ).min(axis=1, initial=np.inf)
        home = masks == 0
        plain = np.where(home, self.leg[worlds, pos, 0], plain)
        tolled = np.where(home, self.via[worlds, pos, 0], tolled)
        return plain, tolled

    def family(
        self,
        open_mask: int,
        blocked_mask: int,
        pos: list[int],
        visited: list[int],
        child_open: list[int],
        child_blocked: list[int],
        required: list[int],
    ) -> FloatArray:
        """The bound for the children of one state, in one vectorised evaluation.

        Each child knows at most one edge more than the parent (open, blocked). With
        independent edges its distribution over partial worlds is the parent's restricted to
        the worlds that agree, renormalised. With correlated ones (scenarios) an edge outside
        the partial worlds moves their distribution too, so each child is evaluated on its own.
        """
        if not self._independent and len(pos) > 1:
            return np.array(
                [
                    self.family(o, b, [q], [v], [o], [b], [r])[0]
                    for q, v, o, b, r in zip(
                        pos, visited, child_open, child_blocked, required, strict=True
                    )
                ]
            )
        bundle = self._bundle(open_mask, blocked_mask)
        worlds, probs = bundle.worlds, bundle.probs
        m = len(pos)
        # Which parent worlds each child keeps: those agreeing on its newly known edge.
        keep = np.ones((m, len(worlds)), dtype=bool)
        for c in range(m):
            extra = (child_open[c] | child_blocked[c]) & ~(open_mask | blocked_mask)
            if extra:
                j = self._j_of_edge.get(extra.bit_length() - 1)
                if j is not None:
                    is_open = ((worlds >> j) & 1).astype(bool)
                    keep[c] = is_open if child_open[c] & extra else ~is_open
        weights = np.where(keep, probs[None, :], 0.0)
        weights /= weights.sum(axis=1, keepdims=True)
        visited_a = np.array(visited, dtype=np.int64)
        masks = bundle.sure[None, :] & ~visited_a[:, None]
        plain, tolled = self._gather(pos, worlds, masks)
        required_a = np.array(required, dtype=np.int64)
        proof = (required_a[:, None] & ~bundle.hopeful[None, :]) != 0
        uncertain = required_a[:, None] & bundle.hopeful[None, :] & ~bundle.sure[None, :]
        choice = np.where(proof, tolled, plain)
        if uncertain.any():
            # Visit them all, or learn that one is cut off (a blocked attempt and its toll).
            everything = self._gather(pos, worlds, masks | uncertain)[0]
            choice = np.where(~proof & (uncertain != 0), np.minimum(everything, tolled), choice)
        if self._has_regions and proof.any():
            known = np.array(child_open, dtype=np.int64) | np.array(child_blocked, dtype=np.int64)
            ambiguous = self.problem.all_edges & ~known
            tolls = self.border_tolls(
                bundle.region_targets[None],
                bundle.region_border[None],
                required_a[:, None],
                ambiguous[:, None],
            )
            choice = np.where(proof, choice + tolls, choice)
        values = np.where(keep, choice, 0.0)
        result: FloatArray = (weights * values).sum(axis=1)
        return result

    def _gather(
        self, pos: list[int], worlds: IntArray, masks: IntArray
    ) -> tuple[FloatArray, FloatArray]:
        """Plain and tolled bounds (m, n) for child `c` at `pos[c]` and masks `masks[c]`."""
        if self._stacked:
            for q in set(pos):
                if not self._filled[q]:
                    self._stack[0, q], self._stack[1, q] = self._column(q)
                    self._filled[q] = True
            pos_a = np.array(pos, dtype=np.int64)[:, None]
            return (
                self._stack[0][pos_a, worlds[None, :], masks],
                self._stack[1][pos_a, worlds[None, :], masks],
            )
        pairs = [self._lookup(pos[c], worlds, masks[c]) for c in range(len(pos))]
        return np.stack([a for a, _ in pairs]), np.stack([b for _, b in pairs])

    def __call__(
        self, pos: int, visited: int, open_mask: int, blocked_mask: int, required: int
    ) -> float:
        """Lower bound on the optimal expected cost-to-go of one state.

        `required` is the mask of targets still to visit (unvisited, and reachable when every
        ambiguous edge counts as open).
        """
        value = self.family(
            open_mask, blocked_mask, [pos], [visited], [open_mask], [blocked_mask], [required]
        )
        return float(value[0])


def _toll_table(
    table: FloatArray, leg: FloatArray, via: FloatArray, *, compiled: bool = True
) -> FloatArray:
    """Held-Karp over stops (0 = home, 1.. = targets) with one toll stop on one of the legs.

    `table` is the plain (W, 2**T, S) table over `leg` (W, S, S); `via` (W, S, S) is the leg
    with the cheapest toll stop inserted. The compiled core builds it when it can (the same
    sums and minima); `compiled=False` runs this NumPy reference.
    """
    if compiled and core is not None:
        built: FloatArray = core.toll_table(
            *(np.ascontiguousarray(a, dtype=np.float64) for a in (table, leg, via))
        )
        return built
    n_targets = table.shape[2] - 1
    out = np.empty_like(table)
    out[:, 0, :] = via[:, :, 0]
    groups = masks_by_popcount(n_targets)
    for size in range(1, n_targets + 1):
        masks = groups[size]
        best = np.full((table.shape[0], len(masks), table.shape[2]), np.inf)
        for i in range(n_targets):
            bit = 1 << i
            rows = np.flatnonzero(masks & bit)
            if rows.size == 0:
                continue
            rest = masks[rows] ^ bit
            # Toll later in the tour, or on the leg to this target.
            later = leg[:, None, :, i + 1] + out[:, rest, i + 1][:, :, None]
            now = via[:, None, :, i + 1] + table[:, rest, i + 1][:, :, None]
            best[:, rows, :] = np.minimum(best[:, rows, :], np.minimum(later, now))
        out[:, masks, :] = best
    return out
