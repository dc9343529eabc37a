"""Has the boat reached a waypoint? GPS fixes gated by quality, a radius with hysteresis, and
a pass-by rule.

The seed paper's field run needed a manual restart because GPS noise at an edge's end hid the
arrival. Here a fix counts only when its quality is good enough; consecutive good fixes
inside the radius confirm arrival, and once inside, a fix stays inside up to the larger
leave radius (noise that jumps out and back does not reset the count). A boat that passes the
end of its leg within the leave radius has arrived too, even if no fix fell inside the radius.
Where the fix is poor (trees on the shore), single fixes are not trusted, but the mean of the
last `average` of them is: its noise shrinks with their number, so a boat that waits at the
end under trees is still seen to arrive. (The executor's timer does not count poor fixes.)
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from onboard.executor.mission import Point

__all__ = ["Arrival", "Fix"]


@dataclass(frozen=True)
class Fix:
    """A position in the mission's local frame (metres) with its quality.

    quality: 0 no fix, 1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float (NMEA GGA).
    """

    x: float
    y: float
    quality: int = 1
    hdop: float = 1.0
    heading_rad: float = 0.0
    speed_mps: float = 0.0

    @property
    def xy(self) -> Point:
        return self.x, self.y


@dataclass
class Arrival:
    goal: Point
    before: Point  # the previous point of the leg, to tell when the boat has passed the goal
    radius_m: float = 4.0
    leave_radius_m: float = 8.0
    confirm: int = 2
    min_quality: int = 1
    max_hdop: float = 5.0
    average: int = 10
    inside: int = 0
    poor: deque[Point] = field(default_factory=deque)

    def good(self, fix: Fix) -> bool:
        return fix.quality >= self.min_quality and fix.hdop <= self.max_hdop

    def update(self, fix: Fix) -> bool:
        """Feed a fix; True once the boat has arrived."""
        if fix.quality < self.min_quality:
            return False  # no fix says nothing
        if fix.hdop > self.max_hdop:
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
        if self.inside >= self.confirm:
            return True
        return d <= self.leave_radius_m and self._past(fix.xy)

    def _past(self, p: Point) -> bool:
        """Beyond the goal along the leg's last segment."""
        (ax, ay), (bx, by) = self.before, self.goal
        dx, dy = bx - ax, by - ay
        length2 = dx * dx + dy * dy
        if length2 == 0:
            return False
        return ((p[0] - bx) * dx + (p[1] - by) * dy) / length2 > 0
