"""Exports for other tools: one branch of a policy as a QGroundControl mission (`.plan`).

Boats that run ArduPilot Rover can fly one branch (one world's route) as a plain waypoint
mission: QGroundControl opens the file, and uploads it as MAVLink `MAV_CMD_NAV_WAYPOINT`
items. Each leg is simplified to the waypoints that keep the route within `tolerance_m` of the
waterway; targets keep their exact position and a hold time for sampling, at the first arrival
only. A blocked attempt is a turn-back: out to where the blockage is expected and back, with
no hold and no arrival beyond it.
"""

from __future__ import annotations

import math
from typing import Any

from shapely.geometry import LineString

from server.branches import BranchRoute
from shared.planning.instance import Instance

__all__ = ["qgc_plan"]

MAV_CMD_NAV_WAYPOINT = 16
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_TYPE_SURFACE_BOAT = 11


def _simplified(leg: list[list[float]], tolerance_m: float) -> list[list[float]]:
    """The leg with fewer points, within `tolerance_m` of it; its ends are kept."""
    if len(leg) <= 2:
        return leg
    lat = math.radians(leg[0][1])
    sx, sy = 111_320.0 * math.cos(lat), 110_540.0  # metres per degree, locally
    line = LineString([(x * sx, y * sy) for x, y in leg]).simplify(tolerance_m)
    return [[x / sx, y / sy] for x, y in line.coords]


def _item(number: int, lon: float, lat: float, hold_s: float, radius_m: float) -> dict[str, Any]:
    return {
        "type": "SimpleItem",
        "autoContinue": True,
        "command": MAV_CMD_NAV_WAYPOINT,
        "doJumpId": number,
        "frame": MAV_FRAME_GLOBAL_RELATIVE_ALT,
        # hold (s), acceptance radius (m), pass radius, yaw (none), lat, lon, altitude
        "params": [hold_s, radius_m, 0, None, lat, lon, 0],
        "Altitude": 0,
        "AltitudeMode": 1,
        "AMSLAltAboveTerrain": None,
    }


def qgc_plan(
    instance: Instance,
    branch: BranchRoute,
    *,
    hold_s: float = 60.0,
    tolerance_m: float = 2.0,
    acceptance_m: float = 3.0,
    cruise_speed_mps: float = 1.0,
) -> dict[str, Any]:
    """A QGroundControl plan file (JSON) of one branch, home at the mission's start."""
    targets = set(instance.targets)
    sampled: set[Any] = set()
    start = branch.polylines[0][0]
    items: list[dict[str, Any]] = []
    for leg, line in zip(branch.legs, branch.polylines, strict=True):
        points = _simplified(line, tolerance_m)
        for lon, lat in points[1:-1]:
            items.append(_item(len(items) + 1, lon, lat, 0.0, acceptance_m))
        node = leg.end
        # A turn-back ends where it began: no arrival beyond the blockage, and no sample.
        hold = hold_s if not leg.blocked and node in targets and node not in sampled else 0.0
        if not leg.blocked and node in targets:
            sampled.add(node)
        lon, lat = points[-1]
        items.append(_item(len(items) + 1, lon, lat, hold, acceptance_m))
    outcomes = ", ".join(
        f"{o['edge'][0]}-{o['edge'][1]} {o['state']}" for o in branch.branch.as_dict()["outcomes"]
    )
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "Voyageur",
        "mission": {
            "version": 2,
            "firmwareType": MAV_AUTOPILOT_ARDUPILOTMEGA,
            "vehicleType": MAV_TYPE_SURFACE_BOAT,
            "cruiseSpeed": cruise_speed_mps,
            "hoverSpeed": cruise_speed_mps,
            "plannedHomePosition": [start[1], start[0], 0],
            "items": items,
        },
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "voyageur": {
            "outcomes": outcomes or "no stochastic edge attempted",
            "probability": branch.branch.probability,
            "cost_m": branch.branch.cost,
        },
    }
