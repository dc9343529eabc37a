"""Pictures of what the planner did: a policy on its lake graph, benchmark timings, regrets."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.colors

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import matplotlib.ticker as mticker
import networkx as nx
import numpy as np
import numpy.typing as npt
from matplotlib.lines import Line2D

from server.branches import branch_routes
from server.graph.figure import ROUTE, passage_colour, save_figure, scale_bar
from shared.planning.bench import BenchRecord
from shared.planning.instance import Instance, NodeId
from shared.planning.policy import Policy, branches
from shared.planning.routes import branch_legs
from shared.planning.season import SeasonResult

__all__ = ["plot_bench", "plot_comparison", "plot_policy", "plot_season"]

BLOCKED = "#d33a2c"  # a passage found blocked, as on the web map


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


@dataclass
class _Panel:
    """One branch drawn: its track, the points where it turns back, what it found."""

    track: list[tuple[float, float]]
    turn_backs: list[tuple[float, float]]
    probability: float
    cost: float
    outcomes: str


def _panels(
    instance: Instance, policy: Policy, graph_geojson: dict[str, Any] | None
) -> tuple[list[_Panel], dict[NodeId, tuple[float, float]], str]:
    """Each branch's track, the nodes' places and the unit: km from the start on the graph's
    water paths when the nodes have lon/lat, else the instance's own coordinates."""
    placed = all(n.lon is not None and n.lat is not None for n in instance.nodes)
    routes = branch_routes(instance, policy, graph_geojson) if placed else None
    if routes is None:
        xy = _layout(instance)
        tracks = [t for t, _ in _routes(instance, policy, xy)]
        return (
            [
                _Panel(t, [], b.probability, b.cost, _outcomes(b.outcomes))
                for t, b in zip(tracks, branches(instance, policy), strict=True)
            ],
            xy,
            "",
        )
    origin = next(n for n in instance.nodes if n.id == instance.start)
    km = _to_km(float(origin.lon or 0), float(origin.lat or 0))
    xy = {n.id: km(float(n.lon or 0), float(n.lat or 0)) for n in instance.nodes}
    panels = []
    for route in routes:
        track = [km(lon, lat) for lon, lat in route.coordinates]
        turns = [
            km(*line[len(line) // 2])
            for leg, line in zip(route.legs, route.polylines, strict=True)
            if leg.blocked
        ]
        b = route.branch
        panels.append(_Panel(track, turns, b.probability, b.cost, _outcomes(b.outcomes)))
    return panels, xy, "km"


def _to_km(lon0: float, lat0: float) -> Callable[[float, float], tuple[float, float]]:
    """lon, lat to km east and north of (lon0, lat0), locally flat (lakes are small)."""
    kx = 111.32 * math.cos(math.radians(lat0))

    def km(lon: float, lat: float) -> tuple[float, float]:
        return ((lon - lon0) * kx, (lat - lat0) * 110.54)

    return km


def _outcomes(outcomes: Sequence[tuple[Any, Any, bool]]) -> str:
    return ", ".join(f"{u}–{v} {'open' if ok else 'blocked'}" for u, v, ok in outcomes) or (
        "no passage tried"
    )


def _arrows(ax: Any, track: list[tuple[float, float]], every_km: float) -> None:
    """Arrowheads along a track, about one per `every_km`, pointing the way it is sailed."""
    since = every_km / 2
    for (x0, y0), (x1, y1) in itertools.pairwise(track):
        step = math.hypot(x1 - x0, y1 - y0)
        since += step
        if since >= every_km and step > 0:
            since = 0.0
            mx, my = (x0 + x1) / 2, (y0 + y1) / 2
            dx, dy = (x1 - x0) / step * every_km * 0.02, (y1 - y0) / step * every_km * 0.02
            ax.annotate(
                "",
                xy=(mx + dx, my + dy),
                xytext=(mx - dx, my - dy),
                arrowprops={"arrowstyle": "-|>", "color": ROUTE, "lw": 0, "mutation_scale": 13},
                zorder=7,
            )


def plot_policy(
    instance: Instance,
    policy: Policy,
    out: Path,
    *,
    title: str = "",
    water: tuple[npt.NDArray[np.float32], tuple[float, float, float, float]] | None = None,
    graph_geojson: dict[str, Any] | None = None,
    max_panels: int = 8,
) -> Path:
    """Every branch of the policy as its own small map, most probable first: the lake (the
    water probability, when given with its WGS84 bounds) under the uncertain passages in the
    web map's colours, the branch's route in purple with arrows for its direction, a red cross
    where a blocked attempt turns back. Axes in km from the start when the nodes have lon/lat."""
    panels, xy, unit = _panels(instance, policy, graph_geojson)
    worlds = len(panels)
    panels = sorted(panels, key=lambda p: -p.probability)[:max_panels]
    cols = min(4, len(panels))
    rows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(3.5 * cols, 3.3 * rows + 1.0),
        dpi=110,
        squeeze=False,
        sharex=True,
        sharey=True,
    )
    xs = [p[0] for p in xy.values()]
    ys = [p[1] for p in xy.values()]
    span = max(max(xs) - min(xs), max(ys) - min(ys)) or 1.0
    origin = next(n for n in instance.nodes if n.id == instance.start)
    for ax, panel in zip(axes.flat, panels, strict=False):
        if water is not None and unit == "km":
            probability, (west, south, east, north) = water
            km = _to_km(float(origin.lon or 0), float(origin.lat or 0))
            (x0, y0), (x1, y1) = km(west, south), km(east, north)
            ax.imshow(probability, cmap="Blues", vmin=0, vmax=1, extent=(x0, x1, y0, y1))
        for e in instance.edges:
            if e.stochastic:
                (a, b), (c, d) = xy[e.u], xy[e.v]
                windy = getattr(e, "kind", None) == "windy"
                ax.plot(
                    [a, c],
                    [b, d],
                    color=passage_colour(e.p_block),
                    lw=2,
                    ls="--" if windy else "-",
                    zorder=3,
                )
        track = np.array(panel.track)
        ax.plot(track[:, 0], track[:, 1], color=ROUTE, lw=2.2, zorder=6)
        _arrows(ax, panel.track, span / 5)
        for tx, ty in panel.turn_backs:
            ax.scatter([tx], [ty], marker="X", s=70, c=BLOCKED, edgecolors="white", zorder=8)
        targets = [xy[t] for t in instance.targets]
        ax.scatter(
            [p[0] for p in targets],
            [p[1] for p in targets],
            s=45,
            c=ROUTE,
            edgecolors="white",
            zorder=9,
        )
        for t in instance.targets:
            ax.annotate(
                str(t), xy[t], xytext=(4, 4), textcoords="offset points", fontsize=7, zorder=10
            )
        sx, sy = xy[instance.start]
        ax.scatter([sx], [sy], marker="s", s=55, c="black", edgecolors="white", zorder=9)
        ax.set_title(
            f"p = {panel.probability:.3f} · {panel.cost / 1000:,.2f} km\n{panel.outcomes}",
            fontsize=8,
        )
        ax.set_aspect("equal")
        ax.margins(0.08)
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    if unit == "km":
        scale_bar(axes.flat[0], span)
        fig.supxlabel("km east of the start", fontsize=9, y=0.05)
        fig.supylabel("km north of the start", fontsize=9)
    fig.legend(
        handles=[
            Line2D([], [], color=ROUTE, lw=2.2, label="route; arrows: the way"),
            Line2D([], [], color=passage_colour(0.1), lw=2, label="passage rarely blocked"),
            Line2D([], [], color=passage_colour(0.6), lw=2, label="often (dashed: windy)"),
            Line2D([], [], marker="X", color=BLOCKED, ls="", label="turns back: blocked"),
            Line2D([], [], marker="s", color="black", ls="", label="start"),
            Line2D([], [], marker="o", color=ROUTE, ls="", label="target"),
        ],
        loc="lower center",
        ncol=6,
        fontsize=7,
        frameon=False,
        bbox_to_anchor=(0.5, 0.0),
    )
    more = f" (the {max_panels} likeliest of {worlds})" if worlds > max_panels else ""
    fig.suptitle(
        (title or f"policy: expected cost {policy.expected_cost:,.1f}")
        + more
        + " — one map per world",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def plot_bench(
    records: Sequence[BenchRecord], out: Path, reference: Sequence[BenchRecord] = ()
) -> Path:
    """Solve time by number of targets and by number of stochastic edges (log scale), and
    the distribution of solve times, beside the Python reference's when it ran too."""
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2), dpi=110)
    engine = records[0].engine if records else "compiled"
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
        ax.set_ylabel(f"solve time, {engine} engine (ms)")
        ax.grid(alpha=0.3)
    for runs, name in ((records, engine), (reference, "python reference")):
        if runs:
            times = np.sort([r.seconds * 1000 for r in runs])
            axes[2].plot(times, np.arange(1, len(times) + 1) / len(times), label=name)
    axes[2].set_xscale("log")
    axes[2].set_xlabel("solve time (ms)")
    axes[2].set_ylabel("fraction of instances solved within")
    axes[2].grid(alpha=0.3)
    axes[2].legend(loc="lower right")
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
        dashed = method.endswith("_independent")  # drawn over the line it shadows
        ax.plot(
            ts,
            [float(np.mean(by_t[t])) for t in ts],
            marker="x" if dashed else "o",
            linestyle="--" if dashed else "-",
            label=method.replace("_", " ", 1).replace("_", " "),
        )
    ax.xaxis.set_major_locator(mticker.MaxNLocator(integer=True))
    ax.set_xlabel("targets")
    ax.set_ylabel("average expected regret (%)")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return save_figure(fig, out)


def plot_season(result: SeasonResult, out: Path) -> Path:
    """A simulated season: how far the posteriors are from the truth, and what each
    mission's plan is expected to sail under the truth, mission by mission."""
    missions = [m.mission for m in result.missions]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6), dpi=110, sharex=True)
    top.plot(
        missions, [m.posterior_error for m in result.missions], marker="o", label="every passage"
    )
    top.plot(
        missions,
        [np.nan if m.observed_error is None else m.observed_error for m in result.missions],
        marker="x",
        linestyle="--",
        label="passages the boats attempted",
    )
    top.axhline(result.satellite_error, color="grey", linestyle=":", label="satellite estimate")
    top.set_ylabel("mean |posterior - true p_block|")
    top.set_ylim(bottom=0)
    top.grid(alpha=0.3)
    top.legend(loc="best", fontsize="small")
    top.set_title(f"{result.lake}: prior worth {result.strength:g} observations")
    km = [m.expected_travel_m / 1000 for m in result.missions]
    bottom.plot(missions, km, marker="o", color=ROUTE, label="plan from the posteriors")
    bottom.axhline(
        result.satellite_travel_m / 1000,
        color="grey",
        linestyle=":",
        label="plan from the satellite alone",
    )
    bottom.axhline(
        result.oracle_travel_m / 1000, color="black", linestyle="--", label="plan knowing the truth"
    )
    bottom.set_xlabel("mission")
    bottom.set_ylabel("expected travel under the truth (km)")
    bottom.xaxis.set_major_locator(mticker.MaxNLocator(integer=True))
    bottom.grid(alpha=0.3)
    bottom.legend(loc="best", fontsize="small")
    return save_figure(fig, out)
