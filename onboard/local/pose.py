"""Where the boat is, as its own sensors tell it: GPS fixes and a compass through one filter.

The Atom PC steers on this estimate, and so does the simulator's local stack (through
`SimulatedNavigation`), so a simulated mission meets the same GPS noise and lag as the
boat: dead reckoning between fixes along the receiver's course over ground (which, unlike the
bow's heading, includes what the current does), pulled a tenth of the way towards each good
fix; the heading is the compass's latest, carried on at its rate of turn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from onboard.executor.arrival import Fix

__all__ = ["PoseFilter", "SimulatedNavigation"]


@dataclass
class PoseFilter:
    """Dead reckoning between fixes, corrected towards each good one; with a compass, the
    heading is the compass's latest, carried on at the rate of turn its last two gave."""

    gain: float = 0.1
    x: float = math.nan
    y: float = math.nan
    heading: float = 0.0
    speed: float = 0.0
    turn_rps: float = 0.0
    course: float | None = None  # over ground, from the last fix that had one and way on
    pulled: tuple[float, float] = (0.0, 0.0)  # towards fixes since `take_pull`, metres
    _compass: tuple[float, float] | None = None  # (when, heading) of the last reading

    @property
    def ready(self) -> bool:
        return not math.isnan(self.x)

    def correct(self, fix: Fix, good: bool, reversing: bool = False) -> None:
        """Take a fix. Speed over ground has no sign: whether the boat backs (an evasive
        manoeuvre) comes from the last command."""
        if self._compass is None:
            self.heading = fix.heading_rad
        self.speed = -abs(fix.speed_mps) if reversing else abs(fix.speed_mps)
        # A course over ground means something only with way on.
        moving = fix.course_rad is not None and abs(fix.speed_mps) > 0.2
        self.course = fix.course_rad if moving else None
        if math.isnan(fix.x):
            return
        if not self.ready:
            self.x, self.y = fix.x, fix.y
        elif good:
            dx, dy = self.gain * (fix.x - self.x), self.gain * (fix.y - self.y)
            self.x += dx
            self.y += dy
            self.pulled = (self.pulled[0] + dx, self.pulled[1] + dy)

    def take_pull(self) -> tuple[float, float]:
        """How far fixes have pulled the estimate since the last call: what the local
        stack's grid must move by (`LocalAutonomy.estimate_pulled`) to stay in the
        odometry frame."""
        pulled, self.pulled = self.pulled, (0.0, 0.0)
        return pulled

    def compass(self, heading: float, now: float) -> None:
        """A compass reading (HDT) heard at `now`: the bow's heading, at most one GPS epoch
        old, where the fix's heading is the epoch before's."""
        if self._compass is not None and now - self._compass[0] > 0.05:
            turned = math.remainder(heading - self._compass[1], math.tau)
            self.turn_rps = turned / (now - self._compass[0])
        self._compass = (now, heading)
        self.heading = heading

    def predict(self, dt: float) -> None:
        if self._compass is not None:
            self.heading = math.remainder(self.heading + self.turn_rps * dt, math.tau)
            if self.course is not None:
                self.course = math.remainder(self.course + self.turn_rps * dt, math.tau)
        if not self.ready:
            return
        if self.course is not None:  # the way the boat goes over the ground, current and all
            self.x += abs(self.speed) * math.cos(self.course) * dt
            self.y += abs(self.speed) * math.sin(self.course) * dt
        else:
            self.x += self.speed * math.cos(self.heading) * dt
            self.y += self.speed * math.sin(self.heading) * dt


@dataclass
class SimulatedNavigation:
    """The boat's GPS (5 Hz: position with metres of noise, speed and course over ground) and
    compass (5 Hz) for a simulated hull, through the Atom's `PoseFilter`: what the local stack
    steers on in simulation."""

    gps_sigma_m: float = 1.0
    speed_sigma_mps: float = 0.05
    compass_sigma_rad: float = 0.02
    every_steps: int = 2  # of 0.1 s: 5 Hz
    filter: PoseFilter = field(default_factory=PoseFilter)
    _steps: int = 0
    _last: tuple[float, float] | None = None

    def step(
        self,
        truth: tuple[float, float, float, float],  # x, y, heading, speed through the water
        t: float,
        dt: float,
        rng: np.random.Generator,
        reversing: bool = False,
    ) -> tuple[float, float, float]:
        """Advance `dt` seconds; the pose estimate (x, y, heading) after this step's readings."""
        x, y, heading, _ = truth
        vx, vy = (
            (0.0, 0.0)
            if self._last is None
            else ((x - self._last[0]) / dt, (y - self._last[1]) / dt)
        )
        self._last = (x, y)
        pose = self.filter
        pose.predict(dt)
        if self._steps % self.every_steps == 0:
            nx, ny = rng.normal(0.0, self.gps_sigma_m, 2)
            ground = max(0.0, math.hypot(vx, vy) + rng.normal(0.0, self.speed_sigma_mps))
            course = math.atan2(vy, vx) + rng.normal(0.0, self.speed_sigma_mps / max(ground, 0.1))
            fix = Fix(x + nx, y + ny, 1, 1.0, heading, ground, math.remainder(course, math.tau))
            pose.correct(fix, True, reversing)
            compass = heading + rng.normal(0.0, self.compass_sigma_rad)
            pose.compass(math.remainder(compass, math.tau), t)
        self._steps += 1
        return pose.x, pose.y, pose.heading
