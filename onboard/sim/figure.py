"""A simulated mission over its map: waterways by what the boat found, obstacles, the track
(like the seed paper's Fig. 19)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from onboard.sim.run import SimOutcome
from onboard.sim.world import World

__all__ = ["plot_mission"]

FOUND = {"traversable": "#1a9c4a", "blocked": "#d33a2c", None: "#e6a700"}


def plot_mission(
    world: World,
    outcome: SimOutcome,
    out: str | Path,
    title: str = "",
    obstacle_scale: float = 3.0,  # drawn larger than life, to be seen on a lake's map
) -> Path:
    mission = world.mission
    fig, ax = plt.subplots(figsize=(8, 7))
    for key, leg in mission.legs.items():
        xs, ys = zip(*leg, strict=True)
        if mission.p_block.get(key, 0) > 0:
            found = outcome.edges[key]["found"]
            truth = outcome.edges[key]["truth"]
            ax.plot(xs, ys, color=FOUND[found], lw=2.5, ls="-" if truth == "traversable" else "--")
        elif key in outcome.edges and outcome.edges[key]["found"] == "blocked":
            # A waterway the policy took as open, found blocked: the boat replanned.
            ax.plot(xs, ys, color=FOUND["blocked"], lw=2.5, ls=":")
        else:
            ax.plot(xs, ys, color="#9aa8b5", lw=1)
    for o in world.obstacles:
        ax.add_patch(Circle((o.x, o.y), o.radius_m * obstacle_scale, color="#5a3825", alpha=0.8))
    if outcome.trajectory:
        tx, ty = zip(*outcome.trajectory, strict=True)
        ax.plot(tx, ty, color="#d35400", lw=1.2, label="boat track")
    for node, (x, y) in mission.nodes.items():
        if node == mission.start:
            ax.plot(x, y, "ks", ms=9, label="start")
        elif node in mission.targets:
            visited = node in outcome.route
            ax.plot(x, y, "o", ms=9, color="#1a9c4a" if visited else "#8e44ad")
            ax.annotate(node, (x, y), textcoords="offset points", xytext=(6, 6), fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    handles, _ = ax.get_legend_handles_labels()
    handles += [
        Line2D([], [], color=FOUND["traversable"], lw=2.5, label="passage found open"),
        Line2D([], [], color=FOUND["blocked"], lw=2.5, label="passage found blocked"),
        Line2D([], [], color=FOUND[None], lw=2.5, label="passage not tried"),
        Line2D([], [], color="#777777", lw=2.5, ls="--", label="dashed: truly blocked"),
        Line2D([], [], color=FOUND["blocked"], lw=2.5, ls=":", label="sure waterway found blocked"),
        Line2D([], [], color="#9aa8b5", lw=1, label="sure waterway"),
    ]
    ax.legend(handles=handles, loc="best", fontsize=8)
    ax.set_title(
        title
        or f"{outcome.targets_visited} of {outcome.targets_reachable} reachable targets, "
        f"{outcome.distance_m / 1000:.2f} km in {outcome.sim_time_s / 3600:.1f} h"
    )
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out
