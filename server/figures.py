"""Pictures of what the planner did: a policy on its lake graph, benchmark timings, regrets."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib
import matplotlib.colors

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import networkx as nx
import numpy as np

from server.graph.figure import passage_colour, save_figure
from shared.planning.bench import BenchRecord
from shared.planning.instance import Instance, NodeId
from shared.planning.policy import Policy, branches
from shared.planning.routes import branch_legs

__all__ = ["plot_bench", "plot_comparison", "plot_policy"]


def _layout(instance: Instance) -> dict[NodeId, tuple[float, float]]:
    if all(n.x is not None and n.y is not None for n in instance.nodes):
        return {n.id: (float(n.x or 0), float(n.y or 0)) for n in instance.nodes}
    if all(n.lon is not None and n.lat is not None for n in instance.nodes):
        return {n.id: (float(n.lon or 0), float(n.lat or 0)) for n in instance.nodes}
    graph = nx.Graph()
    graph.add_nodes_from(n.id for n in instance.nodes)
    graph.add_weighted_edges_from((e.u, e.v, e.cost) for e in instance.edges)
    positions = nx.kamada_kawai_layout(graph, weight="weight")
    return {k: (float(v[0]), float(v[1])) for k, v in positions.items()}


def _routes(
    instance: Instance, policy: Policy, xy: dict[NodeId, tuple[float, float]]
) -> list[tuple[list[tuple[float, float]], float]]:
    """Each branch's track (a blocked attempt a spur to the edge's midpoint and back) with its
    probability, from the shared route model."""
    tracks: list[tuple[list[tuple[float, float]], float]] = []
    for branch, legs in zip(branches(instance, policy), branch_legs(policy), strict=True):
        points = [xy[instance.start]]
        for leg in legs:
            (x0, y0), (x1, y1) = xy[leg.start], xy[leg.far]
            if leg.blocked:
                f = leg.turn_fraction
                points += [(x0 + f * (x1 - x0), y0 + f * (y1 - y0)), (x0, y0)]
            else:
                points.append((x1, y1))
        tracks.append((points, branch.probability))
    return tracks


def plot_policy(instance: Instance, policy: Policy, out: Path, *, title: str = "") -> Path:
    """The lake graph with every branch of the policy, line width by branch probability."""
    xy = _layout(instance)
    fig, ax = plt.subplots(figsize=(8, 6.5), dpi=110)
    for e in instance.edges:
        (x0, y0), (x1, y1) = xy[e.u], xy[e.v]
        if e.stochastic:
            ax.plot(
                [x0, x1],
                [y0, y1],
                ls=(0, (4, 2)),
                lw=2.6,
                color=passage_colour(e.p_block),
                zorder=6,
            )
            ax.annotate(
                f"p={e.p_block:.2f}",
                ((x0 + x1) / 2, (y0 + y1) / 2),
                fontsize=7,
                zorder=7,
                ha="center",
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "alpha": 0.8},
            )
        else:
            ax.plot([x0, x1], [y0, y1], lw=0.6, color="0.82", zorder=1)
    routes = _routes(instance, policy, xy)
    colours = plt.get_cmap("tab10")
    for i, (track, prob) in enumerate(sorted(routes, key=lambda r: -r[1])):
        pts = np.array(track)
        offset = (i - len(routes) / 2) * 0.002 * float(np.ptp(pts[:, 0]) + 1)
        ax.plot(
            pts[:, 0] + offset,
            pts[:, 1] + offset,
            lw=1 + 4 * prob,
            alpha=0.55,
            color=colours(i % 10),
            zorder=3,
            label=f"branch {i + 1}: p = {prob:.3f}",
        )
    tx = [xy[t] for t in instance.targets]
    ax.scatter(
        [p[0] for p in tx],
        [p[1] for p in tx],
        marker="^",
        s=90,
        color="tab:blue",
        edgecolor="k",
        zorder=4,
        label="target",
    )
    sx, sy = xy[instance.start]
    ax.scatter([sx], [sy], marker="*", s=260, color="gold", edgecolor="k", zorder=5, label="start")
    for node_id, (x, y) in xy.items():
        ax.annotate(str(node_id), (x, y), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ramp = matplotlib.colors.ListedColormap([passage_colour(0.6 * i / 255) for i in range(256)])
    mappable = plt.cm.ScalarMappable(cmap=ramp, norm=matplotlib.colors.Normalize(0, 0.6))
    fig.colorbar(mappable, ax=ax, shrink=0.6, label="blocking probability (dashed edges)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title or f"policy: expected cost {policy.expected_cost:,.1f}")
    ax.legend(fontsize=7, loc="best", framealpha=0.85)
    ax.ticklabel_format(useOffset=False, style="plain")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return save_figure(fig, out)


def plot_bench(records: Sequence[BenchRecord], out: Path) -> Path:
    """Solve time by number of targets and by number of stochastic edges (log scale)."""
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2), dpi=110)
    for ax, key, label in (
        (axes[0], "targets", "targets"),
        (axes[1], "stochastic_edges", "stochastic edges"),
    ):
        groups: dict[int, list[float]] = {}
        for r in records:
            groups.setdefault(getattr(r, key), []).append(r.seconds * 1000)
        keys = sorted(groups)
        ax.boxplot([groups[k] for k in keys], tick_labels=[str(k) for k in keys])
        ax.set_yscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("solve time (ms)")
        ax.grid(alpha=0.3)
    times = np.sort([r.seconds * 1000 for r in records])
    axes[2].plot(times, np.arange(1, len(times) + 1) / len(times))
    axes[2].set_xscale("log")
    axes[2].set_xlabel("solve time (ms)")
    axes[2].set_ylabel("fraction of instances")
    axes[2].grid(alpha=0.3)
    fig.suptitle(f"PCCTP-AO* on {len(records)} lake instances (single thread)")
    return save_figure(fig, out)


def plot_comparison(regrets: dict[str, list[tuple[int, float]]], out: Path) -> Path:
    """Average relative expected regret by number of targets, one line per method."""
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
    for method, pairs in regrets.items():
        by_t: dict[int, list[float]] = {}
        for t, regret in pairs:
            by_t.setdefault(t, []).append(regret * 100)
        ts = sorted(by_t)
        ax.plot(ts, [float(np.mean(by_t[t])) for t in ts], marker="o", label=method)
    ax.set_xlabel("targets")
    ax.set_ylabel("average expected regret (%)")
    ax.grid(alpha=0.3)
    ax.legend()
    return save_figure(fig, out)
