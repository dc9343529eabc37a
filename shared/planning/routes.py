"""What a branch of a policy sails, leg by leg: the one route model behind every map, figure
and export of a branch.

A branch's walk is a sequence of legs along graph edges. A leg that reaches its far node is an
*arrival*; an attempt that finds its edge blocked is a *turn-back*: the boat sails out along
the edge to the blockage and back to where it began, and never reaches the far node. Where the
blockage lies is not known before the boat finds it, so a turn-back is drawn to the edge's
midpoint (`TURN_FRACTION`) unless a finer guess is given.

`arrivals(legs, start)` is the node route the boat really stands on, in order; a target is
sampled at its first arrival and never at a turn-back beyond it.
"""

from __future__ import annotations

from dataclasses import dataclass

from shared.planning.instance import NodeId
from shared.planning.policy import Decision, Policy

__all__ = ["TURN_FRACTION", "RouteLeg", "arrivals", "branch_legs"]

TURN_FRACTION = 0.5
"""Where along a blocked edge a turn-back is drawn when nothing better is known."""


@dataclass(frozen=True)
class RouteLeg:
    """One leg along the edge `start`-`far`: an arrival at `far`, or (blocked) a turn-back at
    `turn_fraction` of the way, ending where it began."""

    start: NodeId
    far: NodeId
    blocked: bool = False
    turn_fraction: float = TURN_FRACTION

    @property
    def end(self) -> NodeId:
        """The node the boat stands on when the leg is over."""
        return self.start if self.blocked else self.far


def branch_legs(policy: Policy) -> list[list[RouteLeg]]:
    """Each branch's legs, in the order `shared.planning.policy.branches` lists the branches."""
    out: list[list[RouteLeg]] = []

    def visit(node: Decision, legs: list[RouteLeg]) -> None:
        legs = legs + [RouteLeg(a, b) for a, b in zip(node.path, node.path[1:], strict=False)]
        if node.attempt is None:
            out.append(legs)
            return
        u, v = node.attempt
        assert node.if_traversable is not None and node.if_blocked is not None
        visit(node.if_traversable, [*legs, RouteLeg(u, v)])
        visit(node.if_blocked, [*legs, RouteLeg(u, v, blocked=True)])

    visit(policy.root, [])
    return out


def arrivals(legs: list[RouteLeg], start: NodeId) -> list[NodeId]:
    """The nodes the boat stands on, in order, from `start` (turn-backs add none)."""
    route = [start]
    for leg in legs:
        if not leg.blocked:
            route.append(leg.far)
    return route
