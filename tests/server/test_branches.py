"""Routes of every branch, as the maps and the QGroundControl export draw them: a blocked
attempt is a turn-back, never an arrival beyond the blockage, and a branch samples exactly
the targets it really reaches, once each, in order."""

from __future__ import annotations

import math

import pytest

from server.branches import branch_routes
from server.exports import qgc_plan
from shared.geo import LocalFrame
from shared.planning.instance import Instance
from shared.planning.policy import Policy
from shared.planning.solve import solve

FRAME = LocalFrame(7.0, 46.0)


def _star() -> Instance:
    """Two straits out of the start (0-3, 0-4), each a short cut to a target that the long way
    round (by 5) also reaches: the policy tries both, and in some worlds finds both blocked."""
    xy = {0: (0, 0), 3: (300, 0), 4: (0, 300), 5: (900, 900), 6: (-300, -300)}
    nodes = []
    for i, (x, y) in xy.items():
        lon, lat = FRAME.to_lonlat(x, y)
        nodes.append({"id": i, "lon": lon, "lat": lat})

    def d(a: int, b: int) -> float:
        return round(math.dist(xy[a], xy[b]), 1)

    edges = [
        {"u": 0, "v": 3, "cost": d(0, 3), "p_block": 0.5},
        {"u": 0, "v": 4, "cost": d(0, 4), "p_block": 0.5},
        {"u": 0, "v": 5, "cost": d(0, 5)},
        {"u": 5, "v": 3, "cost": d(5, 3)},
        {"u": 5, "v": 4, "cost": d(5, 4)},
        {"u": 0, "v": 6, "cost": d(0, 6)},
    ]
    return Instance.parse({"nodes": nodes, "edges": edges, "start": 0, "targets": [3, 4, 6]})


@pytest.fixture(scope="module")
def star():
    instance = _star()
    result = solve(instance)
    assert result.policy is not None
    return (
        instance,
        Policy.parse(result.policy),
        branch_routes(instance, Policy.parse(result.policy)),
    )


def test_no_branch_route_steps_over_an_edge_it_finds_blocked(star):
    instance, _, routes = star
    edges = {frozenset((e.u, e.v)) for e in instance.edges}
    turned_back = 0
    for route in routes:
        blocked = {
            frozenset(o["edge"])
            for o in route.branch.as_dict()["outcomes"]
            if o["state"] == "blocked"
        }
        turned_back += bool(blocked)
        for a, b in zip(route.route, route.route[1:], strict=False):
            assert frozenset((a, b)) in edges, (a, b)
            assert frozenset((a, b)) not in blocked, f"{route.route} crosses blocked {a}-{b}"
        assert route.route[0] == route.route[-1] == instance.start
    assert turned_back >= 2, "the fixture must have branches that find a strait blocked"


def test_a_turn_back_is_drawn_to_the_blockage_and_back(star):
    instance, _, routes = star
    where = {n.id: FRAME.to_xy(n.lon, n.lat) for n in instance.nodes}
    for route in routes:
        for leg, line in zip(route.legs, route.polylines, strict=True):
            if not leg.blocked:
                continue
            points = [FRAME.to_xy(lon, lat) for lon, lat in line]
            assert points[0] == pytest.approx(where[leg.start], abs=0.01)
            assert points[-1] == pytest.approx(where[leg.start], abs=0.01)
            farthest = max(math.dist(p, where[leg.start]) for p in points)
            length = math.dist(where[leg.start], where[leg.far])
            assert farthest == pytest.approx(length / 2, rel=0.01)  # out to the midpoint only


def _stood_on(policy: Policy, outcomes) -> list:
    """The nodes the boat stands on in a branch, read from the tree itself: each decision's
    path, and the far end of an attempt only when it was traversable."""
    node, out = policy.root, [policy.root.path[0]]
    for _, _, traversable in outcomes:
        out += node.path[1:]
        assert node.attempt is not None
        if traversable:
            out.append(node.attempt[1])
        child = node.if_traversable if traversable else node.if_blocked
        assert child is not None
        node = child
    return out + node.path[1:]


def test_a_plan_holds_exactly_at_the_targets_its_branch_reaches_once_each_in_order(star):
    instance, policy, routes = star
    position = {n.id: (n.lat, n.lon) for n in instance.nodes}
    for route in routes:
        plan = qgc_plan(instance, route, hold_s=60)
        holds = [tuple(i["params"][4:6]) for i in plan["mission"]["items"] if i["params"][0] > 0]
        reached = []
        for node in _stood_on(policy, route.branch.outcomes):
            if node in instance.targets and node not in reached:
                reached.append(node)
        assert holds == [pytest.approx(position[t]) for t in reached], route.route
        assert sorted(reached) == sorted(instance.targets)  # every target is reachable here
