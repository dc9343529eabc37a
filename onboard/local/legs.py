"""One local stack per leg of the executor's guidance, over one map of the water.

The executor says which global path to follow; each new leg (a new end point, or a change
between open water and an uncertain passage) gets a fresh Lateral BIT* along it, while the
occupancy grid, which lives in the world's frame, carries over. On an uncertain passage
(`attempt`, and the `return` after a timeout) the stack keeps to a narrow corridor and does
not explore sideways: a strait is as wide as it is, and going round what blocks it is not
the local planner's call but the executor's timer's.

The simulator and the Atom PC both drive through this class, with the same wall-clock
deadline on each search (so a seed may sail differently on a busy machine, as a boat would).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from onboard.executor.core import Guidance
from onboard.local.autonomy import AutonomyParameters, LocalAutonomy
from onboard.planning.lateral_bit import LateralBITParameters

__all__ = ["ATOM_DEADLINE_S", "STRAIT", "LegAutonomy"]

ATOM_DEADLINE_S = 0.3
"""Wall-clock seconds a search may take per control step on the Atom PC (of its 0.1 s
period, for the rare long search); the simulator keeps it too."""

# A strait: a narrow window, no exploring sideways, and a shut way searched again every 5 s.
STRAIT = AutonomyParameters(half_width_m=4.0, max_lateral_m=0.0, hold_after_s=5.0, replan_s=5.0)
NARROW_PLANNER = LateralBITParameters(first_batch=150, batch=100, max_batches=3)  # 8 m wide


@dataclass
class LegAutonomy:
    seed: int = 0
    deadline_s: float | None = None  # None: the planner's own deadline
    stack: LocalAutonomy | None = None
    legs: int = 0
    _leg_key: tuple[float, float, bool] | None = None

    def for_guidance(self, guidance: Guidance, phase: str) -> LocalAutonomy | None:
        """The stack for this guidance (a new one on a new leg); None when not following."""
        if guidance.mode != "follow" or len(guidance.path) < 2:
            self._leg_key = None
            return None
        end = guidance.path[-1]
        narrow = phase in {"attempt", "return"}
        key = (round(end[0], 1), round(end[1], 1), narrow)
        if key != self._leg_key or self.stack is None:
            self._new_leg(guidance.path, narrow)
            self._leg_key = key
        return self.stack

    def _new_leg(self, path: list[tuple[float, float]], narrow: bool) -> None:
        planner = NARROW_PLANNER if narrow else LateralBITParameters()
        if self.deadline_s is not None:
            planner = replace(planner, deadline_s=self.deadline_s)
        old = self.stack
        self.stack = LocalAutonomy(
            list(path),
            STRAIT if narrow else AutonomyParameters(),
            planner_params=planner,
            seed=self.seed + self.legs,
        )
        if old is not None:
            self.stack.grid = old.grid  # the map of the water is not the leg's
        self.legs += 1
