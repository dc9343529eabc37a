"""A picture of the lake graph over its water probability."""

from __future__ import annotations

import colorsys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import numpy.typing as npt
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

from server.graph.build import LakeGraph

__all__ = ["ROUTE", "passage_colour", "plot_graph", "plot_probability", "save_figure", "scale_bar"]

ROUTE = "#6b2fb3"  # a policy's route, as on the web map
WINDY = "#e6a700"  # open water that wind can close


def passage_colour(p_block: float) -> tuple[float, float, float]:
    """An uncertain passage's colour, the web map's: yellow when rarely blocked through deep
    orange at p >= 0.6 (green and red mean a passage found open or blocked, never a chance)."""
    t = min(1.0, p_block / 0.6)
    return colorsys.hls_to_rgb((55 - 30 * t) / 360, 0.50 - 0.10 * t, 0.95)


def save_figure(fig: Figure, out: Path) -> Path:
    """Lay out, write (creating the folder) and release a figure."""
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def scale_bar(ax: Axes, extent_km: float) -> None:
    """A scale bar of a round length (about a fifth of the view) in the lower left."""
    nice = [0.1, 0.2, 0.25, 0.5, 1, 2, 2.5, 5, 10, 20, 50]
    length = max([n for n in nice if n <= extent_km / 5] or [nice[0]])
    label = f"{length:g} km" if length >= 1 else f"{length * 1000:g} m"
    ax.add_artist(
        AnchoredSizeBar(
            ax.transData, length, label, "lower left", pad=0.4, frameon=True, size_vertical=0
        )
    )


def _km_grid(
    shape: tuple[int, ...], resolution_m: float, origin: tuple[float, float]
) -> tuple[float, float, float, float]:
    """imshow's extent, in km east and north of `origin` (row, col)."""
    r0, c0 = origin
    k = resolution_m / 1000
    return ((-0.5 - c0) * k, (shape[1] - 0.5 - c0) * k, (r0 - shape[0] + 0.5) * k, (r0 + 0.5) * k)


def plot_probability(
    probability: npt.NDArray[np.float32], out: Path, title: str, resolution_m: float = 10.0
) -> Path:
    """The water probability with axes in km from the area's south-west corner."""
    fig, ax = plt.subplots(figsize=(7, 6), dpi=110)
    extent = _km_grid(probability.shape, resolution_m, (probability.shape[0] - 1, 0))
    image = ax.imshow(probability, cmap="Blues", vmin=0, vmax=1, extent=extent)
    fig.colorbar(image, ax=ax, shrink=0.7, label="water probability")
    scale_bar(ax, extent[1] - extent[0])
    ax.set_xlabel("km east of the area's south-west corner")
    ax.set_ylabel("km north")
    ax.set_title(title)
    return save_figure(fig, out)


def plot_graph(graph: LakeGraph, probability: npt.NDArray[np.float32], out: Path) -> Path:
    """Water probability with the windy area shaded, edges by kind, nodes by role; axes in km
    from the start. The colours are the web map's."""
    fig, ax = plt.subplots(figsize=(8, 7), dpi=110)
    start = next(n for n in graph.nodes if n["id"] == graph.start)
    r0, c0 = float(start["row"]), float(start["col"])
    k = graph.grid.resolution_m / 1000

    def km(rows: list[float], cols: list[float]) -> tuple[list[float], list[float]]:
        return [(c - c0) * k for c in cols], [(r0 - r) * k for r in rows]

    extent = _km_grid(probability.shape, graph.grid.resolution_m, (r0, c0))
    image = ax.imshow(probability, cmap="Blues", vmin=0, vmax=1, extent=extent)
    fig.colorbar(image, ax=ax, shrink=0.7, label="water probability")
    # Outlined dashed in amber, as on the web map (a tint over dark water reads as grey).
    height, width = graph.windy_area.shape
    ax.contour(
        np.linspace(extent[0], extent[1], width),
        np.linspace(extent[3], extent[2], height),
        graph.windy_area.astype(float),
        levels=[0.5],
        colors=WINDY,
        linestyles="--",
        linewidths=1.4,
    )
    windy_p = sorted({round(e.p_block, 2) for e in graph.edges if e.kind == "windy"})
    for e in sorted(graph.edges, key=lambda e: e.p_block):
        xs, ys = km([p[0] for p in e.pixels], [p[1] for p in e.pixels])
        if e.p_block == 0:
            ax.plot(xs, ys, color="white", lw=0.9, alpha=0.8)
            continue
        ax.plot(
            xs, ys, color=passage_colour(e.p_block), lw=2.6, ls="--" if e.kind == "windy" else "-"
        )
        if e.kind != "windy":  # windy crossings share one p, named in the legend
            mid = len(xs) // 2
            ax.annotate(
                f"p = {e.p_block:.2f}",
                (xs[mid], ys[mid]),
                xytext=(0, 9),
                textcoords="offset points",
                ha="center",
                fontsize=8,
                bbox={"boxstyle": "round,pad=0.2", "fc": "white", "alpha": 0.85},
            )
    markers = {
        "start": ("s", "black", 70),
        "target": ("o", ROUTE, 60),
        "pinch": ("o", "0.45", 25),
    }
    for role, (marker, colour, size) in markers.items():
        nodes = [n for n in graph.nodes if n["role"] == role]
        if nodes:
            xs, ys = km([n["row"] for n in nodes], [n["col"] for n in nodes])
            ax.scatter(xs, ys, marker=marker, c=colour, s=size, edgecolors="white", zorder=5)
    handles = [
        Line2D([], [], color=passage_colour(0.3), lw=2.6, label="narrow passage (p blocked)"),
        Line2D(
            [],
            [],
            color=passage_colour(windy_p[0] if windy_p else 0.1),
            lw=2.6,
            ls="--",
            label=f"windy crossing, p = {', '.join(f'{p:.2f}' for p in windy_p) or '-'}",
        ),
        Patch(fill=False, edgecolor=WINDY, ls="--", label="open water that wind can close"),
        Line2D([], [], color="white", lw=1, label="sure water way"),
        Line2D([], [], marker="s", color="black", ls="", label="start"),
        Line2D([], [], marker="o", color=ROUTE, ls="", label="target"),
        Line2D([], [], marker="o", color="0.45", ls="", markersize=4, label="end of a passage"),
    ]
    legend = ax.legend(handles=handles, loc="lower right", fontsize=7, framealpha=0.9)
    legend.get_frame().set_facecolor("#dfe7ee")
    scale_bar(ax, extent[1] - extent[0])
    ax.set_xlabel("km east of the start")
    ax.set_ylabel("km north of the start")
    ax.set_title(
        f"lake graph: {len(graph.nodes)} nodes, {len(graph.edges)} edges, "
        f"{sum(e.p_block > 0 for e in graph.edges)} stochastic"
    )
    return save_figure(fig, out)
