"""What the executor knows of the lake: node positions and each edge's waterway, in metres.

Built from a PCCTP instance (FORMAT.md) and, when the server built the graph from imagery,
its GeoJSON, whose edges carry the geotagged path the boat should follow. Nodes with `x`, `y`
are taken as metres in a local frame; nodes with only `lon`, `lat` are projected onto a local
tangent plane at the start.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import networkx as nx

from shared.geo import LocalFrame

__all__ = ["MissionMap", "Point", "pair", "polyline_length"]

Point = tuple[float, float]


def pair(a: Any, b: Any) -> str:
    """The key of an undirected edge: 'u-v' with the smaller id (as text) first."""
    u, v = sorted((str(a), str(b)))
    return f"{u}-{v}"


def polyline_length(points: list[Point]) -> float:
    return sum(math.dist(p, q) for p, q in itertools.pairwise(points))


@dataclass
class MissionMap:
    nodes: dict[str, Point]
    legs: dict[str, list[Point]]  # pair -> waterway from the smaller id to the larger
    costs: dict[str, float]
    p_block: dict[str, float]
    start: str
    targets: list[str]
    frame: LocalFrame | None = None
    _graph: nx.Graph = field(default_factory=nx.Graph, repr=False)

    @classmethod
    def build(
        cls, instance: dict[str, Any], graph_geojson: dict[str, Any] | None = None
    ) -> MissionMap:
        raw = {str(n["id"]): n for n in instance["nodes"]}
        start = str(instance["start"])
        frame: LocalFrame | None = None
        if all(n.get("x") is not None and n.get("y") is not None for n in raw.values()):
            nodes = {k: (float(n["x"]), float(n["y"])) for k, n in raw.items()}
        elif all(n.get("lon") is not None and n.get("lat") is not None for n in raw.values()):
            frame = LocalFrame(float(raw[start]["lon"]), float(raw[start]["lat"]))
            nodes = {k: frame.to_xy(float(n["lon"]), float(n["lat"])) for k, n in raw.items()}
        else:
            raise ValueError("every node needs x, y (metres) or lon, lat to be sailed")
        paths: dict[str, list[Point]] = {}
        for feature in (graph_geojson or {}).get("features", []):
            props = feature.get("properties", {})
            if frame is None or feature["geometry"]["type"] != "LineString" or "u" not in props:
                continue
            points = [frame.to_xy(lon, lat) for lon, lat in feature["geometry"]["coordinates"]]
            a, b = str(props["u"]), str(props["v"])
            if math.dist(points[0], nodes[a]) > math.dist(points[-1], nodes[a]):
                points.reverse()
            # Exact node positions at the ends; the path between them as the graph drew it.
            points = [nodes[a], *points[1:-1], nodes[b]]
            paths[pair(a, b)] = points if str(a) < str(b) else points[::-1]
        mission = cls(
            nodes=nodes,
            legs={},
            costs={},
            p_block={},
            start=start,
            targets=[str(t) for t in instance["targets"]],
            frame=frame,
        )
        for e in instance["edges"]:
            a, b = str(e["u"]), str(e["v"])
            key = pair(a, b)
            lo, hi = sorted((a, b))
            mission.legs[key] = paths.get(key) or [nodes[lo], nodes[hi]]
            mission.costs[key] = float(e["cost"])
            mission.p_block[key] = float(e.get("p_block") or 0.0)
            mission._graph.add_edge(a, b, weight=float(e["cost"]), key=key)
        return mission

    def leg(self, a: Any, b: Any) -> list[Point]:
        """The waterway from node a to node b."""
        a, b = str(a), str(b)
        points = self.legs[pair(a, b)]
        return list(points) if a < b else points[::-1]

    def leg_length(self, a: Any, b: Any) -> float:
        return polyline_length(self.legs[pair(a, b)])

    def open_route(self, source: str, target: str, edge_states: dict[str, str]) -> list[str]:
        """Shortest node route over edges known open (deterministic or found traversable)."""

        def usable(u: str, v: str, data: dict[str, Any]) -> float | None:
            key = pair(u, v)
            known = edge_states.get(key)
            if self.p_block.get(key, 0.0) > 0 and known != "traversable":
                return None
            return float(data["weight"])

        route: list[str] = nx.shortest_path(self._graph, source, target, weight=usable)
        return route
