"""Every branch of a policy as a geotagged route: for maps, exports and inspection.

The legs come from the shared route model (`shared.planning.routes`): an attempt that finds its
edge blocked is a turn-back, drawn out along the edge's waterway to its midpoint and back, and
never an arrival at the far node.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from shapely.geometry import LineString
from shapely.ops import substring

from shared.planning.instance import Instance, NodeId
from shared.planning.policy import Branch, Policy, branches
from shared.planning.routes import RouteLeg, arrivals, branch_legs

__all__ = ["BranchRoute", "branch_routes", "branches_geojson", "edge_paths"]

LonLat = list[float]


def edge_paths(
    graph_geojson: Mapping[str, Any] | None,
) -> dict[frozenset[Any], list[LonLat]]:
    """Each edge's waterway in a lake graph's GeoJSON (lon, lat), keyed by its two node ids."""
    paths: dict[frozenset[Any], list[LonLat]] = {}
    for feature in (graph_geojson or {}).get("features", []):
        props = feature.get("properties", {})
        if feature["geometry"]["type"] == "LineString" and "u" in props:
            paths[frozenset((props["u"], props["v"]))] = feature["geometry"]["coordinates"]
    return paths


@dataclass
class BranchRoute:
    """One branch: its outcomes and cost, the legs it sails, the nodes it stands on, and each
    leg's waterway (lon, lat)."""

    branch: Branch
    legs: list[RouteLeg]
    route: list[Any]  # the nodes the boat arrives at, in order (turn-backs add none)
    polylines: list[list[LonLat]]  # one per leg; a turn-back goes out and comes back

    @property
    def coordinates(self) -> list[LonLat]:
        out = [self.polylines[0][0]] if self.polylines else []
        for line in self.polylines:
            out.extend(line[1:])
        return out


def branch_routes(
    instance: Instance, policy: Policy, graph_geojson: dict[str, Any] | None = None
) -> list[BranchRoute]:
    """Every branch with its legs, in the order `branches` lists them.

    Legs follow the graph's geotagged waterway paths when the lake graph is known, straight
    lines between node coordinates otherwise.
    """
    where: dict[Any, LonLat] = {
        n.id: [float(n.lon), float(n.lat)]
        for n in instance.nodes
        if n.lon is not None and n.lat is not None
    }
    if len(where) < len(instance.nodes):
        raise ValueError("the instance's nodes have no lon/lat; branches cannot be mapped")
    paths = edge_paths(graph_geojson)

    def waterway(a: NodeId, b: NodeId) -> list[LonLat]:
        leg = paths.get(frozenset((a, b)))
        if leg is None:
            return [where[a], where[b]]
        if (leg[0] != where[a] and leg[-1] == where[a]) or _closer(leg[-1], where[a], leg[0]):
            leg = leg[::-1]
        return [where[a], *leg[1:-1], where[b]]

    out = []
    for branch, legs in zip(branches(instance, policy), branch_legs(policy), strict=True):
        polylines = []
        for leg in legs:
            line = waterway(leg.start, leg.far)
            if leg.blocked:
                there = _cut(line, leg.turn_fraction)
                line = there + there[-2::-1]  # out to the blockage and back the same way
            polylines.append(line)
        here = policy.root.path[0]  # the start, or where a boat replanned from
        if not polylines:
            polylines = [[where[here], where[here]]]
        out.append(BranchRoute(branch, legs, arrivals(legs, here), polylines))
    return out


def branches_geojson(routes: list[BranchRoute]) -> dict[str, Any]:
    """A FeatureCollection with one LineString per branch (index, probability, cost, outcomes,
    the nodes arrived at, and where each blocked attempt turned back)."""
    features = [
        {
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": b.coordinates},
            "properties": {
                "index": i,
                **b.branch.as_dict(),
                "route": b.route,
                "turn_backs": [
                    {"edge": [leg.start, leg.far], "at": line[len(line) // 2]}
                    for leg, line in zip(b.legs, b.polylines, strict=True)
                    if leg.blocked
                ],
            },
        }
        for i, b in enumerate(routes)
    ]
    return {"type": "FeatureCollection", "features": features}


def _cut(line: list[LonLat], fraction: float) -> list[LonLat]:
    """The polyline from its start to `fraction` of its length (metres, locally)."""
    sx = 111_320.0 * math.cos(math.radians(line[0][1]))
    sy = 110_540.0
    metric = LineString([(x * sx, y * sy) for x, y in line])
    part = substring(metric, 0.0, fraction, normalized=True)
    coords = list(part.coords) if part.geom_type == "LineString" else [part.coords[0]] * 2
    return [[x / sx, y / sy] for x, y in coords]


def _closer(p: LonLat, target: LonLat, q: LonLat) -> bool:
    """Is `p` nearer `target` than `q` is (which end of a path a node sits at)."""

    def d(a: LonLat, b: LonLat) -> float:
        return (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2

    return d(p, target) < d(q, target)
