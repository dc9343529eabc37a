"""What the executor knows of the lake: node positions and each edge's waterway, in metres.

Built from a PCCTP instance (FORMAT.md) and, when the server built the graph from imagery,
each edge's geotagged path, which the boat follows. Everything is placed in one local frame
(a tangent plane, `shared.geo.LocalFrame`): nodes with `lon`, `lat` through the frame, which
the package states (or, by default, at the start); nodes with only `x`, `y` are taken as
metres in that frame. A server's nodes carry both, their `x`, `y` in the graph's UTM zone:
their `lon`, `lat` win, so GPS fixes, node positions and waterways share one frame.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import networkx as nx

from shared.errors import PolicyError
from shared.geo import LocalFrame
from shared.messages import EdgePath, ExecutionPackage
from shared.planning.instance import Instance

__all__ = ["MissionMap", "Point", "distance_to_polyline", "pair", "polyline_length"]

Point = tuple[float, float]


def pair(a: Any, b: Any) -> str:
    """The key of an undirected edge: 'u-v' with the smaller id (as text) first."""
    u, v = sorted((str(a), str(b)))
    return f"{u}-{v}"


def polyline_length(points: list[Point]) -> float:
    return sum(math.dist(p, q) for p, q in itertools.pairwise(points))


def distance_to_polyline(p: Point, points: list[Point]) -> float:
    """Metres from `p` to the nearest point of the polyline."""
    if len(points) == 1:
        return math.dist(p, points[0])
    best = math.inf
    for (ax, ay), (bx, by) in itertools.pairwise(points):
        dx, dy = bx - ax, by - ay
        length2 = dx * dx + dy * dy
        t = 0.0 if length2 == 0 else ((p[0] - ax) * dx + (p[1] - ay) * dy) / length2
        t = min(1.0, max(0.0, t))
        best = min(best, math.dist(p, (ax + t * dx, ay + t * dy)))
    return best


@dataclass
class MissionMap:
    nodes: dict[str, Point]
    legs: dict[str, list[Point]]  # pair -> waterway from the smaller id to the larger
    costs: dict[str, float]
    p_block: dict[str, float]
    start: str
    targets: list[str]
    frame: LocalFrame | None = None
    instance: Instance | None = None  # what the boat replans on
    _graph: nx.Graph = field(default_factory=nx.Graph, repr=False)

    @classmethod
    def from_package(
        cls, package: ExecutionPackage, origin_lonlat: tuple[float, float] | None = None
    ) -> MissionMap:
        """The package's mission in its own frame; `origin_lonlat` places a package whose
        nodes have no place on Earth (x, y only) and is refused for one that has."""
        frame = None
        if package.frame is not None:
            if origin_lonlat is not None:
                raise PolicyError(
                    "the package states its frame (origin "
                    f"{package.frame.origin_lon}, {package.frame.origin_lat}); drop --origin"
                )
            frame = LocalFrame(package.frame.origin_lon, package.frame.origin_lat)
        elif origin_lonlat is not None:
            frame = LocalFrame(*origin_lonlat)
        return cls.build(package.instance, package.paths, frame)

    @classmethod
    def build(
        cls,
        instance: Instance,
        paths: Sequence[EdgePath] = (),
        frame: LocalFrame | None = None,
    ) -> MissionMap:
        raw = {str(n.id): n for n in instance.nodes}
        start = str(instance.start)
        if all(n.lon is not None and n.lat is not None for n in raw.values()):
            s = raw[start]
            frame = frame or LocalFrame(float(s.lon or 0.0), float(s.lat or 0.0))
            nodes = {k: frame.to_xy(float(n.lon or 0), float(n.lat or 0)) for k, n in raw.items()}
        elif all(n.x is not None and n.y is not None for n in raw.values()):
            nodes = {k: (float(n.x or 0), float(n.y or 0)) for k, n in raw.items()}
        else:
            raise PolicyError(
                "every node needs lon, lat or x, y (metres) to be sailed; the instance's "
                "nodes have neither for all of them"
            )
        waterways: dict[str, list[Point]] = {}
        for path in paths if frame is not None else ():
            assert frame is not None
            a, b = str(path.u), str(path.v)
            if a not in nodes or b not in nodes:
                raise PolicyError(f"paths: edge {a}-{b} joins a node that is not in the instance")
            points = [frame.to_xy(lon, lat) for lon, lat in path.lonlat]
            if math.dist(points[0], nodes[a]) > math.dist(points[-1], nodes[a]):
                points.reverse()
            # Exact node positions at the ends; the path between them as the graph drew it.
            points = [nodes[a], *points[1:-1], nodes[b]]
            waterways[pair(a, b)] = points if a < b else points[::-1]
        mission = cls(
            nodes=nodes,
            legs={},
            costs={},
            p_block={},
            start=start,
            targets=[str(t) for t in instance.targets],
            frame=frame,
            instance=instance,
        )
        for e in instance.edges:
            a, b = str(e.u), str(e.v)
            key = pair(a, b)
            lo, hi = sorted((a, b))
            mission.legs[key] = waterways.get(key) or [nodes[lo], nodes[hi]]
            mission.costs[key] = e.cost
            mission.p_block[key] = e.p_block
            mission._graph.add_edge(a, b, weight=e.cost, key=key)
        return mission

    def leg(self, a: Any, b: Any) -> list[Point]:
        """The waterway from node a to node b."""
        a, b = str(a), str(b)
        points = self.legs[pair(a, b)]
        return list(points) if a < b else points[::-1]

    def leg_length(self, a: Any, b: Any) -> float:
        return polyline_length(self.legs[pair(a, b)])

    def open_route(self, source: str, target: str, edge_states: dict[str, str]) -> list[str]:
        """Shortest node route over edges known open (deterministic or found traversable,
        never one found blocked); `NetworkXNoPath` when there is none."""

        def usable(u: str, v: str, data: dict[str, Any]) -> float | None:
            key = pair(u, v)
            known = edge_states.get(key)
            if known == "blocked" or (self.p_block.get(key, 0.0) > 0 and known != "traversable"):
                return None
            return float(data["weight"])

        route: list[str] = nx.shortest_path(self._graph, source, target, weight=usable)
        return route
