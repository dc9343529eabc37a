"""A picture of the lake graph over its water probability."""

from __future__ import annotations

import colorsys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import numpy.typing as npt
from matplotlib.figure import Figure

from server.graph.build import LakeGraph

__all__ = ["passage_colour", "plot_graph", "plot_probability", "save_figure"]

COLOURS = {"deterministic": "white", "pinch": "orangered", "windy": "gold"}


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


def plot_probability(probability: npt.NDArray[np.float32], out: Path, title: str) -> Path:
    fig, ax = plt.subplots(figsize=(7, 6), dpi=110)
    image = ax.imshow(probability, cmap="Blues", vmin=0, vmax=1, interpolation="nearest")
    fig.colorbar(image, ax=ax, shrink=0.7, label="water probability")
    ax.set_title(title)
    ax.set_axis_off()
    return save_figure(fig, out)


def plot_graph(graph: LakeGraph, probability: npt.NDArray[np.float32], out: Path) -> Path:
    """Water probability with the windy area shaded, edges by kind, nodes by role."""
    fig, ax = plt.subplots(figsize=(8, 7), dpi=110)
    image = ax.imshow(probability, cmap="Blues", vmin=0, vmax=1, interpolation="nearest")
    fig.colorbar(image, ax=ax, shrink=0.7, label="water probability")
    windy = np.ma.masked_where(~graph.windy_area, graph.windy_area)
    ax.imshow(windy, cmap="autumn", alpha=0.18, interpolation="nearest")
    for e in sorted(graph.edges, key=lambda e: e.kind != "deterministic"):
        rows = [p[0] for p in e.pixels]
        cols = [p[1] for p in e.pixels]
        ax.plot(
            cols,
            rows,
            color=COLOURS["deterministic"] if e.p_block == 0 else passage_colour(e.p_block),
            lw=1.0 if e.kind == "deterministic" else 2.4,
            alpha=0.85,
            ls="-" if e.kind == "deterministic" else "--",
        )
        if e.p_block > 0:
            mid = len(rows) // 2
            ax.annotate(
                f"{e.kind} p={e.p_block:.2f}",
                (cols[mid], rows[mid]),
                fontsize=7,
                color="k",
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "alpha": 0.8},
            )
    markers = {
        "start": ("*", "gold", 240),
        "target": ("^", "limegreen", 90),
        "pinch": ("o", "orangered", 40),
        "waypoint": (".", "0.6", 30),
    }
    for role, (marker, colour, size) in markers.items():
        xs = [n["col"] for n in graph.nodes if n["role"] == role]
        ys = [n["row"] for n in graph.nodes if n["role"] == role]
        if xs:
            ax.scatter(
                xs,
                ys,
                marker=marker,
                c=colour,
                s=size,
                edgecolors="k",
                zorder=5,
                label=role,
            )
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(
        f"lake graph: {len(graph.nodes)} nodes, {len(graph.edges)} edges, "
        f"{sum(e.p_block > 0 for e in graph.edges)} stochastic"
    )
    ax.set_axis_off()
    return save_figure(fig, out)
