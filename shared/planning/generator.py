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
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.planning.instance import Instance

__all__ = ["SuiteSpec", "generate_instance", "generate_suite"]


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
    rng = np.random.default_rng(seed)
    n_bodies = min(1 + n_stochastic // 3, 4, 1 + int(rng.integers(0, 3)))
    centres = rng.uniform([1000, 1000], [9000, 7000], size=(n_bodies, 2))
    radii = rng.uniform(900, 2200, size=n_bodies)
    xy: list[tuple[float, float]] = []
    body: list[int] = []

    def add_node(b: int, near: tuple[float, float] | None = None) -> int:
        if near is None:
            angle, r = rng.uniform(0, 2 * math.pi), radii[b] * math.sqrt(rng.uniform(0.05, 1))
            point = (centres[b][0] + r * math.cos(angle), centres[b][1] + r * math.sin(angle))
        else:
            point = near
        xy.append((round(float(point[0]), 1), round(float(point[1]), 1)))
        body.append(b)
        return len(xy) - 1

    start = add_node(0)
    targets = [add_node(int(rng.integers(0, n_bodies))) for _ in range(n_targets)]
    stochastic: dict[tuple[int, int], dict[str, Any]] = {}
    detour: dict[int, float] = {}
    channels: list[tuple[int, int, float]] = []

    def dist(a: int, b: int) -> float:
        return math.dist(xy[a], xy[b])

    def shore_point(b: int, towards: int) -> tuple[float, float]:
        direction = centres[towards] - centres[b]
        direction /= max(float(np.linalg.norm(direction)), 1e-9)
        jitter = rng.normal(scale=0.25, size=2)
        point = centres[b] + radii[b] * 0.9 * (direction + jitter)
        return float(point[0]), float(point[1])

    # Bodies beyond the first hang off an earlier body: by a pinch point when edges remain,
    # otherwise by a wide deterministic channel.
    budget = n_stochastic
    for b in range(1, n_bodies):
        parent = int(rng.integers(0, b))
        a, c = add_node(parent, shore_point(parent, b)), add_node(b, shore_point(b, parent))
        length = dist(a, c) * rng.uniform(1.0, 1.2)
        if budget > 0:
            stochastic[(a, c)] = {"cost": length, "p_block": rng.uniform(0.1, 0.8)}
            budget -= 1
        else:
            channels.append((a, c, length))
    attempts = 0
    while budget > 0 and attempts < 1000:
        attempts += 1
        kind = rng.choice(["join", "shortcut", "windy"], p=[0.3, 0.4, 0.3])
        if kind == "join" and n_bodies > 1:
            b1, b2 = (int(x) for x in rng.choice(n_bodies, size=2, replace=False))
            a, c = add_node(b1, shore_point(b1, b2)), add_node(b2, shore_point(b2, b1))
            stochastic[(a, c)] = {
                "cost": dist(a, c) * rng.uniform(1.0, 1.2),
                "p_block": rng.uniform(0.1, 0.9),
            }
        elif kind == "windy":
            b = int(rng.integers(0, n_bodies))
            members = [i for i in range(len(xy)) if body[i] == b]
            pairs = [(i, j) for i in members for j in members if i < j and dist(i, j) > 1200]
            pairs = [pair for pair in pairs if pair not in stochastic]
            if not pairs:
                continue
            a, c = pairs[int(rng.integers(0, len(pairs)))]
            stochastic[(a, c)] = {"cost": dist(a, c), "p_block": rng.uniform(0.03, 0.2)}
            # The sheltered way round follows the shore, through a waypoint off the line.
            mid = (np.array(xy[a]) + np.array(xy[c])) / 2
            normal = np.array([xy[a][1] - xy[c][1], xy[c][0] - xy[a][0]]) / dist(a, c)
            off = mid + normal * dist(a, c) * rng.uniform(0.3, 0.6) * rng.choice([-1, 1])
            add_node(b, (float(off[0]), float(off[1])))
        else:
            b = int(rng.integers(0, n_bodies))
            a, c = add_node(b), add_node(b)
            stochastic[(a, c)] = {
                "cost": dist(a, c) * rng.uniform(1.0, 1.1),
                "p_block": rng.uniform(0.1, 0.9),
            }
            # `c` lies in a bay behind a peninsula: by water it is a long way round.
            detour[c] = float(rng.uniform(800, 3000))
        budget -= 1
    if budget:
        raise RuntimeError(f"could not place {n_stochastic} stochastic edges (seed {seed})")

    edges: list[dict[str, Any]] = []
    for i in range(len(xy)):
        for j in range(i + 1, len(xy)):
            if (i, j) in stochastic:
                spec = stochastic[(i, j)]
                edges.append(
                    {
                        "u": i,
                        "v": j,
                        "cost": round(spec["cost"], 1),
                        "p_block": round(float(spec["p_block"]), 3),
                    }
                )
            elif body[i] == body[j]:
                cost = dist(i, j) * rng.uniform(1.05, 1.35) + detour.get(i, 0) + detour.get(j, 0)
                edges.append({"u": i, "v": j, "cost": round(cost, 1)})
    existing = {(e["u"], e["v"]) for e in edges}
    for a, c, length in channels:
        if (min(a, c), max(a, c)) not in existing:
            edges.append({"u": min(a, c), "v": max(a, c), "cost": round(length, 1)})
    return Instance.parse(
        {
            "name": f"lake_s{seed}_t{n_targets}_k{n_stochastic}",
            "nodes": [{"id": i, "x": x, "y": y} for i, (x, y) in enumerate(xy)],
            "edges": edges,
            "start": start,
            "targets": targets,
        }
    )


def generate_suite(spec: SuiteSpec = SuiteSpec()) -> list[Instance]:
    """The benchmark suite, in a fixed order; the same spec always gives the same instances."""
    suite = []
    for k in range(spec.min_edges, spec.max_edges + 1):
        for t in range(spec.min_targets, spec.max_targets + 1):
            for r in range(spec.per_cell):
                suite.append(generate_instance(spec.seed * 100_003 + k * 1009 + t * 31 + r, t, k))
    return suite
