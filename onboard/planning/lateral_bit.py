"""Lateral BIT*: an anytime sampling planner around the global path (Sehn, Collier, Barfoot 2023).

Batch Informed Trees (BIT*) searched in curvilinear coordinates (p along the global path, q
to its left), as VT&R3 and the seed paper's boat use it:

- an edge costs its length in (p, q) weighted by the mean of (1 + alpha q^2) along it, so
  the cheapest path is the global path itself and detours pay for leaving it;
- the tree grows backwards from the goal, so when the boat moves only its connection to the
  tree changes, and when a new obstacle cuts the best path only the part of the tree between
  the obstacle and the boat is pruned and repaired;
- samples are pre-seeded along the global path, then drawn in batches (400 first, 150
  after) in a window of the path ahead (at most 40 m along by 30 m across), within the
  informed set once a solution is known;
- edges are checked lazily, in the plane, against the occupancy grid's obstacle map;
- given the room an obstacle map leaves (metres beyond its margin), an edge also pays for
  running within `near_m` of that margin, so that where there is room the path keeps off
  it: a path along the margin's edge leaves a boat set by a current, or a pose estimate a
  few decimetres off, no clearance to lose. (The hard margin stays what keeps the hull off;
  this is what keeps it from grazing that margin.)

A search stops at its first solution plus `improve_batches` batches, or when `max_batches`
batches are spent without one. One that runs out of a call's `deadline_s` before any
solution keeps its queues and goes on at the next call (the caller holds station meanwhile):
on a slow or busy computer a search takes more control steps, and still ends.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from onboard.planning.curvilinear import Curvilinear

__all__ = ["LateralBIT", "LateralBITParameters", "PlanResult", "PlanStatus", "Window"]

Array = npt.NDArray[np.float64]
Blocked = Callable[[Array], npt.NDArray[np.bool_]]  # plane points (n, 2) -> in collision
Room = Callable[[Array], Array]  # plane points (n, 2) -> metres beyond the margin (<= 0: in it)


@dataclass(frozen=True)
class LateralBITParameters:
    alpha: float = 0.05  # 1 + alpha q^2: a 5 m offset costs 2.25 times the length
    first_batch: int = 400
    batch: int = 150
    seed_spacing_m: float = 1.0
    eta: float = 1.1  # neighbour radius, as a multiple of BIT*'s r(n)
    min_radius_m: float = 2.5
    check_step_m: float = 0.25
    start_clearance_m: float = 1.2  # the boat's own surroundings are not checked
    improve_batches: int = 1
    max_batches: int = 8
    max_samples: int = 1500  # a tree this big stops growing until pruning makes room
    deadline_s: float = 1.0  # per call; a search cut short goes on at the next call
    min_expansions: int = 10  # ... after at least this much work in every call
    resume_within_m: float = 2.0  # ... unless the boat moved further meanwhile
    near_m: float = 1.5  # with a room map: edges within this of the margin cost more,
    near_weight: float = 2.0  # ... up to 1 + this times as much right at its edge


@dataclass(frozen=True)
class Window:
    """Where samples are drawn, in curvilinear coordinates."""

    p_min: float
    p_max: float
    q_min: float
    q_max: float

    @property
    def area(self) -> float:
        return (self.p_max - self.p_min) * (self.q_max - self.q_min)


class PlanStatus(StrEnum):
    """How a call to `LateralBIT.plan` ended."""

    SOLVED = "solved"  # a collision-free path to the goal
    SEARCHING = "searching"  # out of time before a first solution: the next call goes on
    NO_PATH = "no_path"  # none in this window within the budget


@dataclass
class PlanResult:
    """What a call to `LateralBIT.plan` found: its status, and when solved the path (in the
    curvilinear frame and in the plane) and its cost."""

    status: PlanStatus
    path_pq: list[tuple[float, float]] = field(default_factory=list)
    path_xy: list[tuple[float, float]] = field(default_factory=list)
    cost: float = math.inf
    batches: int = 0
    samples: int = 0
    checks: int = 0
    seconds: float = 0.0
    first_solution_s: float = math.nan
    repaired: bool = False

    @property
    def solved(self) -> bool:
        return self.status is PlanStatus.SOLVED


@dataclass
class _Tree:
    """Samples and tree vertices together, indexed alike; vertex 0 is the goal (the root)."""

    pq: Array
    xy: Array  # the same points in the plane
    g: Array  # cost to the goal through the tree (inf for a sample)
    parent: npt.NDArray[np.intp]
    children: list[set[int]] = field(default_factory=list)

    @property
    def n(self) -> int:
        return len(self.pq)

    def add(self, points: Array, xy: Array) -> None:
        k = len(points)
        self.pq = np.vstack([self.pq, points])
        self.xy = np.vstack([self.xy, xy])
        self.g = np.concatenate([self.g, np.full(k, math.inf)])
        self.parent = np.concatenate([self.parent, np.full(k, -1, dtype=np.intp)])
        self.children.extend(set() for _ in range(k))

    def subtree(self, root: int) -> list[int]:
        out, stack = [], [root]
        while stack:
            i = stack.pop()
            out.append(i)
            stack.extend(self.children[i])
        return out


def _edge_key(v: int, x: int) -> tuple[int, int]:
    """The search cache's key for the edge v-x: (lower, higher), or (v, -1) for v to the boat."""
    return (v, x) if x < 0 or v < x else (x, v)


@dataclass
class _Search:
    """A search in progress: its queues survive a call cut short by the deadline."""

    start: Array  # the boat in (p, q), where this search connects to
    start_xy: tuple[float, float]
    repaired: bool = False
    c_best: float = math.inf
    best_parent: int = -1
    batches: int = 0
    checks: int = 0
    spent_s: float = 0.0  # in earlier calls
    first_s: float | None = None
    h: Array = field(default_factory=lambda: np.empty(0))
    qv: list[tuple[float, int]] | None = None  # None: between batches
    qe: list[tuple[float, int, int]] = field(default_factory=list)
    expanded: set[int] = field(default_factory=set)
    cache: dict[tuple[int, int], float] = field(default_factory=dict)  # surcharge; inf: blocked


class LateralBIT:
    def __init__(
        self,
        path: list[tuple[float, float]],
        params: LateralBITParameters | None = None,
        seed: int = 0,
    ) -> None:
        self.frame = Curvilinear(path)
        self.p = params or LateralBITParameters()
        self.rng = np.random.default_rng(seed)
        self.tree: _Tree | None = None
        self.goal: tuple[float, float] | None = None
        self.window: Window | None = None
        self._kd: cKDTree | None = None
        self._radius = self.p.min_radius_m
        # The last search that found nothing stopped on its deadline, not on its limits: the
        # way may be open and the computer merely slow (the tree keeps growing next call).
        self.out_of_time = False
        self._pending: _Search | None = None
        self._expansions = 0  # in the current call
        self._room: Room | None = None  # this call's room map (None: no nearness cost)

    # Costs

    def _cost(self, a: Array, b: Array) -> Array:
        """Length in (p, q) weighted by the mean of 1 + alpha q^2 along the straight edge
        (exact: the mean of q^2 over a line from qa to qb is (qa^2 + qa qb + qb^2) / 3)."""
        d = np.hypot(b[..., 0] - a[..., 0], b[..., 1] - a[..., 1])
        qa, qb = a[..., 1], b[..., 1]
        out: Array = d * (1.0 + self.p.alpha * (qa * qa + qa * qb + qb * qb) / 3.0)
        return out

    def _free_many(
        self, a: Array, b: Array, blocked: Blocked, start_xy: Array
    ) -> tuple[npt.NDArray[np.bool_], Array]:
        """Which plane segments a[i] -> b[i] miss every obstacle, and each one's surcharge
        for running near one (0 without a room map): all checked in one call.

        Edges are short (a few metres), so a straight segment between the mapped ends stands
        for the (p, q) line; the boat's own surroundings are not checked, so that a boat
        drifting into an obstacle's margin can still plan its way out. The surcharge is
        `near_weight` times the mean of (1 - room / near_m)^2 over the edge's points (0 for a
        point `near_m` or more beyond the margin): the edge costs 1 + surcharge times its
        cost in open water."""
        a, b = np.atleast_2d(a), np.atleast_2d(b)
        longest = float(np.hypot(*(b - a).T).max()) if len(a) else 0.0
        n = max(2, math.ceil(longest / self.p.check_step_m) + 1)
        t = np.linspace(0.0, 1.0, n)[None, :, None]
        pts = (a[:, None, :] + (b - a)[:, None, :] * t).reshape(-1, 2)
        away = np.hypot(*(pts - start_xy).T) > self.p.start_clearance_m
        surcharge = np.zeros(len(a))
        if self._room is not None:
            closeness = np.clip(1.0 - self._room(pts) / self.p.near_m, 0.0, 1.0) ** 2
            surcharge = self.p.near_weight * closeness.reshape(len(a), n).mean(axis=1)
        hit = blocked(pts) & away
        free: npt.NDArray[np.bool_] = np.logical_not(hit.reshape(len(a), n).any(axis=1))
        return free, surcharge

    # The tree

    def reset(self, goal: tuple[float, float], window: Window) -> None:
        """A new tree rooted at `goal` (p, q), seeded along the global path in the window."""
        self.goal, self.window = goal, window
        self._pending = None
        tree = _Tree(
            pq=np.array([goal], dtype=float),
            xy=self.frame.to_xy([goal[0]], [goal[1]]),
            g=np.array([0.0]),
            parent=np.array([-1], dtype=np.intp),
            children=[set()],
        )
        lo, hi = max(window.p_min, 0.0), min(window.p_max, self.frame.length)
        seeds = np.arange(lo, hi, self.p.seed_spacing_m)
        seeds = seeds[np.abs(seeds - goal[0]) > 1e-6]
        tree.add(np.column_stack([seeds, np.zeros_like(seeds)]), self.frame.to_xy(seeds, 0 * seeds))
        self.tree = tree
        self._sample(self.p.first_batch, math.inf, None)

    def _sample(self, count: int, c_best: float, start: Array | None) -> None:
        assert self.tree is not None and self.window is not None and self.goal is not None
        w, goal = self.window, np.asarray(self.goal)
        out: list[Array] = []
        tries = 0
        while sum(len(o) for o in out) < count and tries < 20:
            tries += 1
            pts = np.column_stack(
                [
                    self.rng.uniform(w.p_min, w.p_max, count),
                    self.rng.uniform(w.q_min, w.q_max, count),
                ]
            )
            if math.isfinite(c_best) and start is not None:
                # The informed set: (p, q) distance is a lower bound on an edge's cost.
                f = np.hypot(*(pts - goal).T) + np.hypot(*(pts - start).T)
                pts = pts[f < c_best]
            out.append(pts)
        pts = np.vstack(out)[:count] if out else np.empty((0, 2))
        self.tree.add(pts, self.frame.to_xy(pts[:, 0], pts[:, 1]))
        self._kd = cKDTree(self.tree.pq)
        n = self.tree.n
        r = 2.0 * math.sqrt(1.5 * (w.area / math.pi) * math.log(n) / n) if n > 1 else 1.0
        self._radius = max(self.p.min_radius_m, self.p.eta * r)

    def _prune_samples(self, c_best: float, start: Array) -> npt.NDArray[np.intp] | None:
        """Forget samples that cannot improve the solution (BIT*'s pruning, samples only)
        or that the boat has left behind; the new index of each old one (-1: gone), or None
        when nothing went."""
        tree = self.tree
        assert tree is not None and self.goal is not None
        goal = np.asarray(self.goal)
        f = np.hypot(*(tree.pq - goal).T) + np.hypot(*(tree.pq - start).T)
        behind = tree.pq[:, 0] < start[0] - 2.0  # the boat has left these behind
        keep = (tree.parent >= 0) | ((f < c_best) & ~behind)
        keep[0] = True
        if keep.all():
            return None
        index: npt.NDArray[np.intp] = np.where(keep, np.cumsum(keep) - 1, -1)
        children = [{int(index[c]) for c in tree.children[i]} for i in np.flatnonzero(keep)]
        parent = tree.parent[keep].copy()
        parent[parent >= 0] = index[parent[parent >= 0]]
        self.tree = _Tree(tree.pq[keep], tree.xy[keep], tree.g[keep], parent, children)
        self._kd = cKDTree(self.tree.pq)
        return index

    def _detach(self, child: int) -> None:
        """Cut `child` (and everything hanging from it) off the tree: samples again."""
        tree = self.tree
        assert tree is not None
        parent = int(tree.parent[child])
        if parent >= 0:
            tree.children[parent].discard(child)
        for i in tree.subtree(child):
            tree.g[i], tree.parent[i] = math.inf, -1
            tree.children[i] = set()

    def _set_parent(self, x: int, v: int, g: float) -> None:
        tree = self.tree
        assert tree is not None
        old = int(tree.parent[x])
        if old >= 0:
            tree.children[old].discard(x)
        tree.parent[x] = v
        tree.children[v].add(x)
        delta = g - tree.g[x] if math.isfinite(tree.g[x]) else None
        tree.g[x] = g
        if delta is not None:
            for d in tree.subtree(x)[1:]:
                tree.g[d] += delta

    # Planning

    def plan(
        self,
        start_xy: tuple[float, float],
        blocked: Blocked,
        improve: bool = True,
        room: Room | None = None,
        deadline_s: float | None = None,
    ) -> PlanResult:
        """The cheapest collision-free path from the boat to the goal found within the
        budget (`SOLVED`), or why there is none yet (`SEARCHING`, `NO_PATH`). The tree (and
        what it learnt) is kept for the next call.

        With `improve=False` an intact tree is only reconnected to the boat (the cheapest
        collision-free edge from a vertex near it), which is all a boat that moved a little
        needs; the full search runs when that fails or the tree was cut.

        A search that runs out of `deadline_s` before any solution is not thrown away: it
        stops where it is (`SEARCHING`) and the next call goes on from there,
        even if a new obstacle cut the tree meanwhile, unless the boat moved more than
        `resume_within_m`. Each call does at least `min_expansions` vertex expansions
        first, so a slow computer still finishes every search, only over more calls.

        With `room` (metres of water beyond the obstacles' margin at plane points), edges
        near that margin cost more (`near_m`, `near_weight`); the tree's costs are brought
        up to date with the map at every call. `deadline_s` stands for the parameters' for
        this call (a caller that has already spent part of its own budget)."""
        began = time.perf_counter()
        self._room = room
        if self.tree is None or self.goal is None:
            raise RuntimeError("LateralBIT.plan before reset(goal, window)")
        self.out_of_time = False
        sxy = np.asarray(start_xy, dtype=float)
        repaired = self._repair(sxy, blocked)
        begun = self._begin(start_xy, sxy, blocked, improve, repaired, began)
        if isinstance(begun, PlanResult):
            return begun
        search = begun
        self._cache = search.cache
        self._checks = search.checks
        start, sxy = search.start, np.asarray(search.start_xy)
        self._expansions = 0  # at least min_expansions in each call before the deadline counts

        limit_s = self.p.deadline_s if deadline_s is None else deadline_s

        def out_of_time() -> bool:
            return (
                self._expansions >= self.p.min_expansions and time.perf_counter() - began > limit_s
            )

        while True:
            tree = self.tree
            assert tree is not None and self._kd is not None
            if search.qv is None:  # a new batch: every vertex may lead to the boat anew
                search.h = np.hypot(*(tree.pq - start).T)  # cost-to-boat heuristic
                h = search.h
                # The boat connects to vertices; it is never itself a vertex.
                search.qv = [
                    (float(tree.g[i] + h[i]), int(i)) for i in np.flatnonzero(tree.parent >= 0)
                ]
                search.qv.append((float(h[0]), 0))
                heapq.heapify(search.qv)
                search.qe, search.expanded = [], set()
            cut_short = self._run_queues(search, start, sxy, blocked, out_of_time, began)
            found = math.isfinite(search.c_best)
            if cut_short and not found:  # go on from here next call
                return self._suspend(search, began)
            search.qv = None
            search.batches += 1
            if cut_short or search.batches >= self.p.max_batches:
                break
            if found and (
                out_of_time()
                or search.batches > self.p.improve_batches
                or tree.n >= self.p.max_samples
            ):
                break
            if tree.n >= 2 * self.p.max_samples:
                break  # dense enough: no path in this window
            index = self._prune_samples(search.c_best, start)
            if index is not None:
                if search.best_parent >= 0:
                    search.best_parent = int(index[search.best_parent])
                self._cache = search.cache = {
                    (int(index[i]), int(index[j]) if j >= 0 else -1): surcharge
                    for (i, j), surcharge in self._cache.items()
                    if index[i] >= 0 and (j < 0 or index[j] >= 0)
                }
            self._sample(self.p.batch, search.c_best, start)
            if not found and out_of_time():  # the next batch at the next call
                return self._suspend(search, began)
        if search.best_parent < 0:
            return self._unsolved(PlanStatus.NO_PATH, began)
        return self._result(
            search.best_parent,
            search.c_best,
            start,
            search.start_xy,
            search.batches,
            began - search.spent_s,
            search.first_s,
            search.repaired,
        )

    def _begin(
        self,
        start_xy: tuple[float, float],
        sxy: Array,
        blocked: Blocked,
        improve: bool,
        repaired: bool,
        began: float,
    ) -> _Search | PlanResult:
        """The search this call goes on with: the one left unfinished, when the boat is still
        near where it started; else a new one. Or, for a boat that only moved (`improve`
        off, the tree intact), its reconnection to the tree, which is the result."""
        search, self._pending = self._pending, None
        if search is not None and math.dist(search.start_xy, start_xy) > self.p.resume_within_m:
            search = None  # it connects to where the boat was: start over (the tree is kept)
        elif search is not None and repaired:
            # Go on: what the cut detached has no cost now and leads nowhere, which the
            # queues see as they pop it. (Starting over instead would redo the same first
            # expansions, along the straight line through the new obstacle, at every call
            # while a camera keeps refining its edge: a search that never ends.)
            search.cache.clear()
            search.repaired = True
        if search is not None:
            return search
        start = np.asarray(self.frame.to_pq(*start_xy))
        if not improve and not repaired:
            best_parent, c_best = self._reconnect(start, sxy, blocked)
            if best_parent >= 0:
                self._checks = 0
                first_s = time.perf_counter() - began
                return self._result(best_parent, c_best, start, start_xy, 0, began, first_s, False)
        return _Search(start, (float(sxy[0]), float(sxy[1])), repaired=repaired)

    def _run_queues(
        self,
        search: _Search,
        start: Array,
        sxy: Array,
        blocked: Blocked,
        out_of_time: Callable[[], bool],
        began: float,
    ) -> bool:
        """Work through one batch's vertex and edge queues until they are spent, the best
        path can no longer improve, or time is up (then True: cut short)."""
        tree = self.tree
        assert tree is not None and search.qv is not None
        qv, qe, expanded, h = search.qv, search.qe, search.expanded, search.h
        cut_short = False
        while qv or qe:
            if out_of_time():
                cut_short = True
                break
            while qv and (not qe or qv[0][0] <= qe[0][0]):
                key, v = heapq.heappop(qv)
                if v in expanded or key > tree.g[v] + h[v] + 1e-9 or key >= search.c_best:
                    continue
                expanded.add(v)
                self._expansions += 1
                self._expand(v, start, sxy, h, search.c_best, qe, blocked)
            if not qe:
                break
            value, v, x = heapq.heappop(qe)
            if value >= search.c_best:
                break
            if x < 0:  # v to the boat (checked when queued)
                # Queued before a cut (in an earlier call), v may lead nowhere now.
                surcharge = self._surcharge(v, -1, sxy, blocked)
                value = float(tree.g[v] + self._cost(tree.pq[v], start) * (1.0 + surcharge))
                if value >= search.c_best:
                    continue
                search.c_best, search.best_parent = value, v
                if search.first_s is None:
                    search.first_s = search.spent_s + time.perf_counter() - began
                continue
            surcharge = self._surcharge(v, x, sxy, blocked)
            g_new = float(tree.g[v] + self._cost(tree.pq[v], tree.pq[x]) * (1.0 + surcharge))
            if g_new + h[x] >= search.c_best or g_new >= tree.g[x] - 1e-9:
                continue
            self._set_parent(x, v, g_new)
            expanded.discard(x)
            heapq.heappush(qv, (g_new + float(h[x]), x))
        return cut_short

    def _suspend(self, search: _Search, began: float) -> PlanResult:
        """Keep a search that ran out of time before any solution, for the next call."""
        search.checks = self._checks
        search.spent_s += time.perf_counter() - began
        self._pending = search
        self.out_of_time = True
        return self._unsolved(PlanStatus.SEARCHING, began)

    def _unsolved(self, status: PlanStatus, began: float) -> PlanResult:
        tree = self.tree
        return PlanResult(
            status,
            samples=tree.n if tree is not None else 0,
            checks=self._checks,
            seconds=time.perf_counter() - began,
        )

    @property
    def searching(self) -> bool:
        """A search ran out of time before its first solution and goes on next call."""
        return self._pending is not None

    def _reconnect(self, start: Array, start_xy: Array, blocked: Blocked) -> tuple[int, float]:
        """The tree vertex near the boat with the cheapest collision-free way to the goal."""
        tree = self.tree
        assert tree is not None and self._kd is not None
        near = np.asarray(self._kd.query_ball_point(start, self._radius), dtype=np.intp)
        near = near[(tree.parent[near] >= 0) | (near == 0)]
        if near.size == 0:
            return -1, math.inf
        free, surcharge = self._free_many(
            tree.xy[near], np.broadcast_to(start_xy, (len(near), 2)), blocked, start_xy
        )
        if not free.any():
            return -1, math.inf
        costs = self._cost(tree.pq[near], start) * (1.0 + surcharge)
        values = np.where(free, tree.g[near] + costs, np.inf)
        k = int(np.argmin(values))
        return int(near[k]), float(values[k])

    def _surcharge(self, v: int, x: int, start_xy: Array, blocked: Blocked) -> float:
        """The surcharge of the edge v-x (x = -1: v to the boat) for running near an
        obstacle, from the search's cache or, when a cut cleared that, checked again (inf:
        blocked now)."""
        key = _edge_key(v, x)
        surcharge = self._cache.get(key)
        if surcharge is None:
            tree = self.tree
            assert tree is not None
            end = start_xy if x < 0 else tree.xy[x]
            free, extra = self._free_many(tree.xy[v], end, blocked, start_xy)
            surcharge = float(extra[0]) if free[0] else math.inf
            self._cache[key] = surcharge
        return surcharge

    def _result(
        self,
        best_parent: int,
        c_best: float,
        start: Array,
        start_xy: tuple[float, float],
        batches: int,
        began: float,
        first_s: float | None,
        repaired: bool,
    ) -> PlanResult:
        tree = self.tree
        assert tree is not None
        chain = [best_parent]
        while chain[-1] != 0:
            chain.append(int(tree.parent[chain[-1]]))
            if chain[-1] < 0 or len(chain) > tree.n:
                raise RuntimeError(f"Lateral BIT*: vertex {best_parent} does not lead to the goal")
        path_pq = [(float(start[0]), float(start[1]))] + [
            (float(tree.pq[i, 0]), float(tree.pq[i, 1])) for i in chain
        ]
        path_xy = [(float(start_xy[0]), float(start_xy[1]))] + [
            (float(tree.xy[i, 0]), float(tree.xy[i, 1])) for i in chain
        ]
        return PlanResult(
            status=PlanStatus.SOLVED,
            path_pq=path_pq,
            path_xy=path_xy,
            cost=c_best,
            batches=batches,
            samples=tree.n,
            checks=self._checks,
            seconds=time.perf_counter() - began,
            first_solution_s=first_s if first_s is not None else math.nan,
            repaired=repaired,
        )

    def _expand(
        self,
        v: int,
        start: Array,
        start_xy: Array,
        h: Array,
        c_best: float,
        qe: list[tuple[float, int, int]],
        blocked: Blocked,
    ) -> None:
        """Queue v's edges that could improve the solution, collision-checked together:
        one vectorised check of a vertex's few dozen edges costs less than checking them
        one at a time as they come off the queue."""
        tree = self.tree
        assert tree is not None and self._kd is not None
        pq, xy = tree.pq, tree.xy
        gv = float(tree.g[v])
        if h[v] <= self._radius:
            open_water = float(self._cost(pq[v], start))
            if gv + open_water < c_best:  # the surcharge only adds: check the edge only then
                value = gv + open_water * (1.0 + self._surcharge(v, -1, start_xy, blocked))
                if value < c_best:
                    heapq.heappush(qe, (value, v, -1))
        near = np.asarray(self._kd.query_ball_point(pq[v], self._radius), dtype=np.intp)
        near = near[(near != v) & (near != tree.parent[v])]
        if near.size == 0:
            return
        costs = self._cost(pq[v], pq[near])
        values = gv + costs + h[near]
        better = (values < c_best) & (gv + costs < tree.g[near] - 1e-9)
        near, values = near[better], values[better]
        if near.size == 0:
            return
        # Each edge's surcharge, known from the cache or checked now (inf: blocked).
        cache = self._cache
        keys = [_edge_key(v, int(x)) for x in near]
        known = np.array([cache.get(k, math.nan) for k in keys])
        todo = np.isnan(known)
        if todo.any():
            free, surcharge = self._free_many(
                np.broadcast_to(xy[v], (int(todo.sum()), 2)), xy[near[todo]], blocked, start_xy
            )
            self._checks += int(todo.sum())
            known[todo] = np.where(free, surcharge, math.inf)
            for i, value in zip(np.flatnonzero(todo), known[todo], strict=True):
                cache[keys[i]] = float(value)
        values = np.where(np.isfinite(known), values + costs[better] * known, math.inf)
        for x, value in zip(near, values, strict=True):
            if value < c_best:
                heapq.heappush(qe, (float(value), v, int(x)))

    def _repair(self, start_xy: Array, blocked: Blocked) -> bool:
        """Prune what a new obstacle cut: every tree edge now in collision loses the part of
        the tree on the boat's side of it (its child's subtree), which is then re-grown.
        With a room map, the edges left are costed again (the map moved on since they were
        added) and a search still going on re-queues the vertices whose cost changed."""
        tree = self.tree
        assert tree is not None
        children = np.flatnonzero(tree.parent >= 0)
        if children.size == 0:
            return False
        parents = tree.parent[children]
        free, surcharge = self._free_many(tree.xy[parents], tree.xy[children], blocked, start_xy)
        for child in children[~free]:
            if tree.parent[child] >= 0:  # not already cut with an ancestor
                self._detach(int(child))
        if self._room is not None:
            edge = np.full(tree.n, math.nan)
            edge[children] = self._cost(tree.pq[parents], tree.pq[children]) * (1.0 + surcharge)
            self._recost(edge)
        return not bool(free.all())

    def _recost(self, edge: Array) -> None:
        """Every tree vertex's cost to the goal from its edge costs (`edge[i]`: i's edge to
        its parent), root first; a pending search's queue learns the changed ones."""
        tree = self.tree
        assert tree is not None
        old = tree.g.copy()
        order = [0]
        for i in order:  # grows as it goes: breadth first from the goal
            for c in tree.children[i]:
                tree.g[c] = tree.g[i] + edge[c]
                order.append(c)
        search = self._pending
        if search is None or search.qv is None:
            return
        with np.errstate(invalid="ignore"):  # inf - inf: cut off before and now
            changed = np.flatnonzero(np.abs(tree.g - old) > 1e-9)
        for v in changed:
            search.expanded.discard(int(v))
            heapq.heappush(search.qv, (float(tree.g[v] + search.h[v]), int(v)))
