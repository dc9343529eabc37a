"""Do an instance's edge costs agree with where its nodes are?

The planner trusts `cost`; the boat (and the simulator) sails the waterway between the nodes.
When the two disagree, a policy's expected cost says nothing about the travel it will take, so
the tools warn: an edge cheaper than the straight line between its nodes is impossible, and an
edge whose cost differs from the way the boat will sail it (given those lengths) by more than
`tolerance` misleads.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from shared.geo import LocalFrame
from shared.planning.instance import Instance, NodeId

__all__ = ["COST_TOLERANCE", "cost_warnings", "node_positions"]

COST_TOLERANCE = 0.2


def node_positions(instance: Instance) -> dict[NodeId, tuple[float, float]] | None:
    """Node positions in metres: x, y when every node has them, else lon, lat on a tangent
    plane at the start; None when the nodes have no coordinates."""
    if all(n.x is not None and n.y is not None for n in instance.nodes):
        return {n.id: (float(n.x or 0), float(n.y or 0)) for n in instance.nodes}
    if all(n.lon is not None and n.lat is not None for n in instance.nodes):
        start = next(n for n in instance.nodes if n.id == instance.start)
        frame = LocalFrame(float(start.lon or 0), float(start.lat or 0))
        return {n.id: frame.to_xy(float(n.lon or 0), float(n.lat or 0)) for n in instance.nodes}
    return None


def cost_warnings(
    instance: Instance,
    sailed_m: Mapping[frozenset[NodeId], float] | None = None,
    tolerance: float = COST_TOLERANCE,
) -> list[str]:
    """One line per edge whose cost disagrees with the geometry, naming the edge and the fix.

    With `sailed_m` (the length the boat will sail along each edge), a cost more than
    `tolerance` off that length is reported; without, a cost more than `tolerance` below the
    straight line between the nodes."""
    where = node_positions(instance)
    if where is None:
        return []
    out: list[str] = []
    for edge in instance.edges:
        straight = math.dist(where[edge.u], where[edge.v])
        sailed = (sailed_m or {}).get(frozenset((edge.u, edge.v)))
        if sailed is not None and sailed > 0 and abs(edge.cost - sailed) > tolerance * sailed:
            out.append(
                f"edge {edge.u}-{edge.v} costs {edge.cost:,.0f} m but the boat sails "
                f"{sailed:,.0f} m along it: expected costs will not match the travel; correct "
                "the cost or the node coordinates"
            )
        elif sailed is None and edge.cost < (1 - tolerance) * straight:
            out.append(
                f"edge {edge.u}-{edge.v} costs {edge.cost:,.0f} m but its nodes are "
                f"{straight:,.0f} m apart in a straight line, and no waterway is shorter: "
                "correct the cost or the node coordinates"
            )
    return out
