"""Every branch of a policy as a geotagged route: for maps, exports and inspection."""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

from shared.planning.instance import Instance
from shared.planning.policy import Branch, Decision, Policy, branches

__all__ = ["BranchRoute", "branch_routes", "branches_geojson"]


def _edge_paths(graph_geojson: dict[str, Any] | None) -> dict[frozenset[Any], list[list[float]]]:
    paths: dict[frozenset[Any], list[list[float]]] = {}
    for feature in (graph_geojson or {}).get("features", []):
        props = feature.get("properties", {})
        if feature["geometry"]["type"] == "LineString" and "u" in props:
            paths[frozenset((props["u"], props["v"]))] = feature["geometry"]["coordinates"]
    return paths


def _route(policy: Policy) -> list[list[Any]]:
    """Node routes of every branch, in the order `branches` lists them."""
    routes: list[list[Any]] = []

    def visit(node: Decision, route: list[Any]) -> None:
        route = route + node.path[1:] if route else list(node.path)
        if node.attempt is None:
            routes.append(route)
            return
        u, v = node.attempt
        assert node.if_traversable is not None and node.if_blocked is not None
        visit(node.if_traversable, [*route, v])
        visit(node.if_blocked, [*route, v, u])  # to the blockage and back

    visit(policy.root, [])
    return routes


@dataclass
class BranchRoute:
    """One branch: its outcomes and cost, the nodes it visits, and each leg's waterway."""

    branch: Branch
    route: list[Any]
    legs: list[list[list[float]]]  # one polyline (lon, lat) per consecutive pair of nodes

    @property
    def coordinates(self) -> list[list[float]]:
        out = [self.legs[0][0]] if self.legs else []
        for leg in self.legs:
            out.extend(leg[1:])
        return out


def branch_routes(
    instance: Instance, policy: Policy, graph_geojson: dict[str, Any] | None = None
) -> list[BranchRoute]:
    """Every branch with its legs, in the order `branches` lists them.

    Legs follow the graph's geotagged waterway paths when the lake graph is known, straight
    lines between node coordinates otherwise. A blocked attempt is drawn to the far end of
    the edge and back.
    """
    where: dict[Any, list[float]] = {
        n.id: [float(n.lon), float(n.lat)]
        for n in instance.nodes
        if n.lon is not None and n.lat is not None
    }
    if len(where) < len(instance.nodes):
        raise ValueError("the instance's nodes have no lon/lat; branches cannot be mapped")
    paths = _edge_paths(graph_geojson)
    out = []
    for branch, route in zip(branches(instance, policy), _route(policy), strict=True):
        legs = []
        for a, b in itertools.pairwise(route):
            leg = paths.get(frozenset((a, b)))
            if leg is None:
                legs.append([where[a], where[b]])
                continue
            if (leg[0] != where[a] and leg[-1] == where[a]) or _closer(leg[-1], where[a], leg[0]):
                leg = leg[::-1]
            legs.append([where[a], *leg[1:-1], where[b]])
        if not legs:
            legs = [[where[route[0]], where[route[0]]]]
        out.append(BranchRoute(branch, route, legs))
    return out


def branches_geojson(routes: list[BranchRoute]) -> dict[str, Any]:
    """A FeatureCollection with one LineString per branch (index, probability, cost, outcomes,
    the node route)."""
    features = [
        {
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": b.coordinates},
            "properties": {"index": i, **b.branch.as_dict(), "route": b.route},
        }
        for i, b in enumerate(routes)
    ]
    return {"type": "FeatureCollection", "features": features}


def _closer(p: list[float], target: list[float], q: list[float]) -> bool:
    """Is `p` nearer `target` than `q` is (which end of a path a node sits at)."""

    def d(a: list[float], b: list[float]) -> float:
        return (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2

    return d(p, target) < d(q, target)
