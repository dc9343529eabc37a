"""A simple path follower standing in for the local planner and controller (issue 7).

It has their interfaces: the local planner turns the executor's global path into a local
path (`plan`), the controller turns the local path and the pose into speed and turn-rate
commands (`command`). Here the local path is the global one and the controller is pure
pursuit with a lookahead.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Protocol

from onboard.executor.core import Guidance
from onboard.executor.mission import Point

__all__ = ["Controller", "LocalPlanner", "PassThroughPlanner", "Pose", "PurePursuit"]


@dataclass(frozen=True)
class Pose:
    x: float
    y: float
    heading: float
    speed: float


class LocalPlanner(Protocol):
    def plan(self, guidance: Guidance, pose: Pose) -> list[Point]: ...


class Controller(Protocol):
    def command(self, path: list[Point], pose: Pose, speed_mps: float) -> tuple[float, float]: ...


class PassThroughPlanner:
    def plan(self, guidance: Guidance, pose: Pose) -> list[Point]:
        return guidance.path if guidance.mode == "follow" else []


@dataclass
class PurePursuit:
    lookahead_m: float = 4.0
    turn_gain: float = 1.5
    slow_within_m: float = 6.0

    def command(self, path: list[Point], pose: Pose, speed_mps: float) -> tuple[float, float]:
        if not path:
            return 0.0, 0.0
        here = (pose.x, pose.y)
        target = path[-1]
        travelled = 0.0
        for p, q in itertools.pairwise(path):
            travelled += math.dist(p, q)
            if travelled >= self.lookahead_m and math.dist(q, here) >= self.lookahead_m:
                target = q
                break
        bearing = math.atan2(target[1] - pose.y, target[0] - pose.x)
        error = math.remainder(bearing - pose.heading, math.tau)
        to_end = math.dist(here, path[-1])
        speed = speed_mps * min(1.0, max(0.3, to_end / self.slow_within_m))
        if abs(error) > math.pi / 2:
            speed *= 0.3  # turn nearly on the spot before going on
        return speed, self.turn_gain * error
