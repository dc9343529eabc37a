"""The boat's keep-in area: the mission's waterways widened by a margin, one polygon.

The autopilot gets it as an inclusion fence (its own breach action stops the boat even if the
Atom is gone), and the Atom checks its pose against the same polygon. The package carries the
waterways of every edge, so the fence follows the water the plan uses, not the whole lake.
"""

from __future__ import annotations

from shapely.geometry import LineString, Point, Polygon
from shapely.ops import unary_union

from onboard.executor.mission import MissionMap

__all__ = ["MAX_VERTICES", "mission_fence"]

MAX_VERTICES = 70
"""ArduPilot keeps about 70 fence points in its default storage; fewer upload faster."""


def mission_fence(mission: MissionMap, margin_m: float = 30.0) -> Polygon:
    """The waterways of every edge, widened by `margin_m`, as one polygon in the mission's
    local frame (metres), simplified to at most `MAX_VERTICES` vertices."""
    shapes = [
        LineString(points) if len(points) > 1 else Point(points[0])
        for points in mission.legs.values()
    ]
    # Four segments a quarter circle: round enough for a fence, few points to upload.
    area = unary_union([s.buffer(margin_m, quad_segs=4) for s in shapes])
    if not isinstance(area, Polygon):  # pieces the margin does not join: their hull
        area = area.convex_hull
    outline = Polygon(area.exterior)  # no holes: a fence has one boundary
    tolerance = 1.0
    while len(outline.exterior.coords) - 1 > MAX_VERTICES:
        outline = Polygon(outline.exterior.simplify(tolerance))
        tolerance *= 1.5
    return outline
