"""Seeded lake-like PCCTP instances shaped like the seed paper's high-level graphs.

A lake is one to four water bodies. Nodes are the start, the targets and the endpoints of
stochastic edges; inside a body every pair of nodes is joined by a deterministic path a little
longer than the straight line. Stochastic edges are of three kinds:

- *join*: a pinch point (narrow strait, weeds) between two bodies, often the only way across;
- *shortcut*: a pinch point across a peninsula, much shorter than the way round;
- *windy*: a long crossing of open water, with a small blocking probability.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shared.planning.instance import Instance

__all__ = [
    "WATER_LEVELS",
    "SuiteSpec",
    "generate_instance",
    "generate_suite",
    "water_level_scenarios",
]


@dataclass(frozen=True)
class SuiteSpec:
    """A benchmark suite: every (edges, targets) pair in range, `per_cell` seeds each."""

    min_edges: int = 1
    max_edges: int = 10
    min_targets: int = 2
    max_targets: int = 10
    per_cell: int = 3
    seed: int = 2023

    @property
    def size(self) -> int:
        cells = (self.max_edges - self.min_edges + 1) * (self.max_targets - self.min_targets + 1)
        return cells * self.per_cell


def generate_instance(seed: int, n_targets: int, n_stochastic: int) -> Instance:
    """One lake instance with exactly `n_targets` targets and `n_stochastic` stochastic edges."""
    lake = _Lake(np.random.default_rng(seed), n_stochastic)
    start = lake.add_node(0)
    targets = [lake.add_node(int(lake.rng.integers(0, lake.n_bodies))) for _ in range(n_targets)]
    budget = lake.hang_bodies(n_stochastic)
    attempts = 0
    while budget > 0 and attempts < 1000:
        attempts += 1
        budget -= lake.add_stochastic()
    if budget:
        raise RuntimeError(f"could not place {n_stochastic} stochastic edges (seed {seed})")
    return Instance.parse(
        {
            "name": f"lake_s{seed}_t{n_targets}_k{n_stochastic}",
            "nodes": [{"id": i, "x": x, "y": y} for i, (x, y) in enumerate(lake.xy)],
            "edges": lake.edges(),
            "start": start,
            "targets": targets,
        }
    )


@dataclass
class _Lake:
    """A lake being drawn: its water bodies, the nodes in them, the stochastic edges so far.
    Every draw comes from `rng`, in the order the methods are called."""

    rng: np.random.Generator
    n_stochastic: int
    xy: list[tuple[float, float]] = field(default_factory=list)
    body: list[int] = field(default_factory=list)
    stochastic: dict[tuple[int, int], dict[str, Any]] = field(default_factory=dict)
    detour: dict[int, float] = field(default_factory=dict)
    channels: list[tuple[int, int, float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        rng = self.rng
        self.n_bodies = min(1 + self.n_stochastic // 3, 4, 1 + int(rng.integers(0, 3)))
        self.centres = rng.uniform([1000, 1000], [9000, 7000], size=(self.n_bodies, 2))
        self.radii = rng.uniform(900, 2200, size=self.n_bodies)

    def add_node(self, b: int, near: tuple[float, float] | None = None) -> int:
        if near is None:
            angle = self.rng.uniform(0, 2 * math.pi)
            r = self.radii[b] * math.sqrt(self.rng.uniform(0.05, 1))
            point = (
                self.centres[b][0] + r * math.cos(angle),
                self.centres[b][1] + r * math.sin(angle),
            )
        else:
            point = near
        self.xy.append((round(float(point[0]), 1), round(float(point[1]), 1)))
        self.body.append(b)
        return len(self.xy) - 1

    def dist(self, a: int, b: int) -> float:
        return math.dist(self.xy[a], self.xy[b])

    def shore_point(self, b: int, towards: int) -> tuple[float, float]:
        direction = self.centres[towards] - self.centres[b]
        direction /= max(float(np.linalg.norm(direction)), 1e-9)
        jitter = self.rng.normal(scale=0.25, size=2)
        point = self.centres[b] + self.radii[b] * 0.9 * (direction + jitter)
        return float(point[0]), float(point[1])

    def hang_bodies(self, budget: int) -> int:
        """Bodies beyond the first hang off an earlier body: by a pinch point while stochastic
        edges remain, otherwise by a wide deterministic channel. The edges left to place."""
        for b in range(1, self.n_bodies):
            parent = int(self.rng.integers(0, b))
            a = self.add_node(parent, self.shore_point(parent, b))
            c = self.add_node(b, self.shore_point(b, parent))
            length = self.dist(a, c) * self.rng.uniform(1.0, 1.2)
            if budget > 0:
                self.stochastic[(a, c)] = {"cost": length, "p_block": self.rng.uniform(0.1, 0.8)}
                budget -= 1
            else:
                self.channels.append((a, c, length))
        return budget

    def add_stochastic(self) -> int:
        """One more stochastic edge of a random kind: 1 when placed, 0 when this draw found
        no room (a windy crossing needs two nodes of one body far enough apart)."""
        rng = self.rng
        kind = rng.choice(["join", "shortcut", "windy"], p=[0.3, 0.4, 0.3])
        if kind == "join" and self.n_bodies > 1:
            b1, b2 = (int(x) for x in rng.choice(self.n_bodies, size=2, replace=False))
            a, c = (
                self.add_node(b1, self.shore_point(b1, b2)),
                self.add_node(b2, self.shore_point(b2, b1)),
            )
            self.stochastic[(a, c)] = {
                "cost": self.dist(a, c) * rng.uniform(1.0, 1.2),
                "p_block": rng.uniform(0.1, 0.9),
            }
        elif kind == "windy":
            b = int(rng.integers(0, self.n_bodies))
            members = [i for i in range(len(self.xy)) if self.body[i] == b]
            pairs = [(i, j) for i in members for j in members if i < j and self.dist(i, j) > 1200]
            pairs = [pair for pair in pairs if pair not in self.stochastic]
            if not pairs:
                return 0
            a, c = pairs[int(rng.integers(0, len(pairs)))]
            self.stochastic[(a, c)] = {"cost": self.dist(a, c), "p_block": rng.uniform(0.03, 0.2)}
            # The sheltered way round follows the shore, through a waypoint off the line.
            mid = (np.array(self.xy[a]) + np.array(self.xy[c])) / 2
            normal = np.array([self.xy[a][1] - self.xy[c][1], self.xy[c][0] - self.xy[a][0]])
            normal /= self.dist(a, c)
            off = mid + normal * self.dist(a, c) * rng.uniform(0.3, 0.6) * rng.choice([-1, 1])
            self.add_node(b, (float(off[0]), float(off[1])))
        else:
            b = int(rng.integers(0, self.n_bodies))
            a, c = self.add_node(b), self.add_node(b)
            self.stochastic[(a, c)] = {
                "cost": self.dist(a, c) * rng.uniform(1.0, 1.1),
                "p_block": rng.uniform(0.1, 0.9),
            }
            # `c` lies in a bay behind a peninsula: by water it is a long way round.
            self.detour[c] = float(rng.uniform(800, 3000))
        return 1

    def edges(self) -> list[dict[str, Any]]:
        """The stochastic edges, a deterministic path between every two nodes of a body, and
        the channels between bodies."""
        edges: list[dict[str, Any]] = []
        for i in range(len(self.xy)):
            for j in range(i + 1, len(self.xy)):
                if (i, j) in self.stochastic:
                    spec = self.stochastic[(i, j)]
                    edges.append(
                        {
                            "u": i,
                            "v": j,
                            "cost": round(spec["cost"], 1),
                            "p_block": round(float(spec["p_block"]), 3),
                        }
                    )
                elif self.body[i] == self.body[j]:
                    way = self.dist(i, j) * self.rng.uniform(1.05, 1.35)
                    cost = way + self.detour.get(i, 0) + self.detour.get(j, 0)
                    edges.append({"u": i, "v": j, "cost": round(cost, 1)})
        existing = {(e["u"], e["v"]) for e in edges}
        for a, c, length in self.channels:
            if (min(a, c), max(a, c)) not in existing:
                edges.append({"u": min(a, c), "v": max(a, c), "cost": round(length, 1)})
        return edges


def generate_suite(spec: SuiteSpec = SuiteSpec()) -> list[Instance]:
    """The benchmark suite, in a fixed order; the same spec always gives the same instances."""
    suite = []
    for k in range(spec.min_edges, spec.max_edges + 1):
        for t in range(spec.min_targets, spec.max_targets + 1):
            for r in range(spec.per_cell):
                suite.append(generate_instance(spec.seed * 100_003 + k * 1009 + t * 31 + r, t, k))
    return suite


WATER_LEVELS = (("low water", 0.3), ("normal water", 0.5), ("high water", 0.2))
"""Scenario names and prior weights of `water_level_scenarios`."""


def water_level_scenarios(instance: Instance) -> Instance:
    """The instance with its straits correlated by the lake's water level.

    Each stochastic edge with probability p is blocked with 1 - (1 - p)**3 at low water, p at
    normal and p / 4 at high water (all within 0.01-0.99); its own `p_block` becomes the
    mixture's marginal, so a reader that ignores the scenarios plans for the same odds per
    edge, independent.
    """
    weights = np.array([w for _, w in WATER_LEVELS])
    rows = []
    edges = []
    for edge in instance.edges:
        if not edge.stochastic:
            edges.append(edge.model_dump(mode="json", exclude_none=True))
            continue
        p = edge.p_block
        levels = np.clip([1 - (1 - p) ** 3, p, p / 4], 0.01, 0.99)
        rows.append((edge, levels))
        marginal = float(np.clip(weights @ levels, 0.01, 0.99))
        edges.append({**edge.model_dump(mode="json", exclude_none=True), "p_block": marginal})
    scenarios = [
        {
            "name": name,
            "weight": weight,
            "p_block": [{"u": e.u, "v": e.v, "p_block": float(lv[s])} for e, lv in rows],
        }
        for s, (name, weight) in enumerate(WATER_LEVELS)
    ]
    document = instance.model_dump(mode="json", exclude_none=True)
    return Instance.parse({**document, "edges": edges, "scenarios": scenarios})
