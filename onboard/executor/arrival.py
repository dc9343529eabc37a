"""Has the boat reached a waypoint? GPS fixes gated by quality and plausibility, a radius with
hysteresis, and a pass-by rule.

The seed paper's field run needed a manual restart because GPS noise at an edge's end hid the
arrival. Here a fix counts only when its quality is good enough; consecutive good fixes
inside the radius confirm arrival, and once inside, a fix stays inside up to the larger
leave radius (noise that jumps out and back does not reset the count). A boat that passes the
end of its leg within the leave radius has arrived too, even if no fix fell inside the radius,
once as many consecutive fixes as confirm an arrival say so (one stray fix never does).
Where the fix is poor (trees on the shore), single fixes are not trusted, but the mean of the
last `average` of them is: its noise shrinks with their number, so a boat that waits at the
end under trees is still seen to arrive. (The executor's timer does not count poor fixes.)

Before any of that, `FixGate` sorts each fix: `none` (no measured position: no fix, dead
reckoning, manual, simulated), `outlier` (farther from the last accepted fix than the boat
could have gone: rejected and counted), `poor` (HDOP over the limit) or `good`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

from onboard.executor.mission import Point
from shared.messages import GOOD_FIX_QUALITIES, ExecutorParameters

__all__ = ["Arrival", "Fix", "FixGate", "FixVerdict"]

FixVerdict = Literal["good", "poor", "outlier", "none"]


@dataclass(frozen=True)
class Fix:
    """A position in the mission's local frame (metres) with its quality.

    quality: 0 no fix, 1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float, 6 dead reckoning (NMEA GGA).
    """

    x: float
    y: float
    quality: int = 1
    hdop: float = 1.0
    heading_rad: float = 0.0
    speed_mps: float = 0.0
    course_rad: float | None = None  # course over ground, where the receiver gives one

    @property
    def xy(self) -> Point:
        return self.x, self.y


@dataclass
class FixGate:
    """Sorts fixes by what they can be trusted for, rejecting impossible jumps.

    A measured fix farther from the last accepted one than `max_speed_mps` could carry the
    boat in the time between (plus `jump_allowance_m` of GPS noise) is an outlier. Should the
    accepted fix itself have been the stray one, `reanchor_after` outliers in a row that
    agree with each other are taken as the truth: the boat is there.
    """

    params: ExecutorParameters
    reanchor_after: int = 5
    rejected: int = 0
    _last: tuple[Point, float] | None = None
    _streak: list[tuple[Point, float]] = field(default_factory=list)

    def check(self, fix: Fix, now: float) -> FixVerdict:
        p = self.params
        if fix.quality not in GOOD_FIX_QUALITIES or math.isnan(fix.x) or math.isnan(fix.y):
            return "none"
        if self._last is not None:
            (lx, ly), lt = self._last
            reach = p.max_speed_mps * max(0.0, now - lt) + p.jump_allowance_m
            if math.dist(fix.xy, (lx, ly)) > reach and not self._consistent(fix, now):
                self.rejected += 1
                return "outlier"
        self._streak.clear()
        self._last = (fix.xy, now)
        return "good" if fix.hdop <= p.max_hdop else "poor"

    def _consistent(self, fix: Fix, now: float) -> bool:
        """Part of a run of fixes that agree with each other but not with the anchor?"""
        p = self.params
        if self._streak:
            (sx, sy), st = self._streak[-1]
            if math.dist(fix.xy, (sx, sy)) > p.max_speed_mps * (now - st) + p.jump_allowance_m:
                self._streak.clear()
        self._streak.append((fix.xy, now))
        return len(self._streak) >= self.reanchor_after


@dataclass
class Arrival:
    goal: Point
    before: Point  # the previous point of the leg, to tell when the boat has passed the goal
    radius_m: float = 4.0
    leave_radius_m: float = 8.0
    confirm: int = 2
    average: int = 10
    inside: int = 0
    poor: deque[Point] = field(default_factory=deque)
    past: int = 0

    def update(self, fix: Fix, verdict: FixVerdict = "good") -> bool:
        """Feed a fix with its gate's verdict; True once the boat has arrived."""
        if verdict in ("none", "outlier"):
            return False  # no measured position says nothing
        if verdict == "poor":
            self.poor.append(fix.xy)
            if len(self.poor) > self.average:
                self.poor.popleft()
            if len(self.poor) < self.average:
                return False
            mean = (
                sum(p[0] for p in self.poor) / len(self.poor),
                sum(p[1] for p in self.poor) / len(self.poor),
            )
            return math.dist(mean, self.goal) <= self.radius_m
        self.poor.clear()
        d = math.dist(fix.xy, self.goal)
        if d <= self.radius_m or (self.inside and d <= self.leave_radius_m):
            self.inside += 1
        else:
            self.inside = 0
        self.past = self.past + 1 if d <= self.leave_radius_m and self._past(fix.xy) else 0
        return self.inside >= self.confirm or self.past >= self.confirm

    def _past(self, p: Point) -> bool:
        """Beyond the goal along the leg's last segment."""
        (ax, ay), (bx, by) = self.before, self.goal
        dx, dy = bx - ax, by - ay
        length2 = dx * dx + dy * dy
        if length2 == 0:
            return False
        return ((p[0] - bx) * dx + (p[1] - by) * dy) / length2 > 0
