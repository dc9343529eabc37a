"""The simulated lake: a sampled true world, obstacles, degraded GPS, wind drift, and the boat.

The true world draws each stochastic edge open or blocked from its blocking probability (or
takes the states given). A blocked edge is closed by an obstacle across its waterway at
mid-length (rocks or weeds in a pinch point, waves on a windy crossing): the boat cannot pass
it, makes no progress, and its timer runs out. Zones of degraded GPS (trees on a shore)
give poor fixes, as real receivers do.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from onboard.executor.arrival import Fix
from onboard.executor.mission import MissionMap, Point, polyline_length
from onboard.local.hull import Hull

__all__ = ["Boat", "Obstacle", "World", "point_along", "solid_at"]


def point_along(points: list[Point], fraction: float) -> Point:
    """The point at `fraction` of a polyline's length."""
    target = polyline_length(points) * fraction
    for p, q in itertools.pairwise(points):
        d = math.dist(p, q)
        if d >= target and d > 0:
            t = target / d
            return p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])
        target -= d
    return points[-1]


def _segment_distance(p: Point, a: Point, b: Point) -> float:
    dx, dy = b[0] - a[0], b[1] - a[1]
    length2 = dx * dx + dy * dy
    t = 0.0 if length2 == 0 else ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / length2
    t = min(1.0, max(0.0, t))
    return math.dist(p, (a[0] + t * dx, a[1] + t * dy))


def _blockage(mission: MissionMap, key: str) -> Obstacle:
    """An obstacle across a blocked edge, where it stays clear of every other waterway.

    Straight-line graphs may cross, and a rock at a crossing would block the other edge too;
    the spot along the middle half of the edge farthest from other legs is chosen, and the
    obstacle is never wider than 45 % of that clearance.
    """
    leg = mission.legs[key]
    others = [pts for k, pts in mission.legs.items() if k != key]
    best, clearance = point_along(leg, 0.5), -1.0
    for fraction in np.linspace(0.25, 0.75, 21):
        p = point_along(leg, float(fraction))
        d = min(
            (_segment_distance(p, a, b) for pts in others for a, b in itertools.pairwise(pts)),
            default=math.inf,
        )
        if d > clearance:
            best, clearance = p, d
    return Obstacle(*best, radius_m=max(1.0, min(8.0, 0.45 * clearance)), kind="blockage")


def _wall(mission: MissionMap, key: str, block: Obstacle, half_m: float = 9.0) -> list[Obstacle]:
    """Rocks every 1.6 m across the leg at the blockage, `half_m` to each side."""
    leg = mission.legs[key]
    nearest = min(
        itertools.pairwise(leg), key=lambda ab: _segment_distance((block.x, block.y), *ab)
    )
    (ax, ay), (bx, by) = nearest
    length = math.hypot(bx - ax, by - ay) or 1.0
    nx, ny = -(by - ay) / length, (bx - ax) / length
    return [
        Obstacle(block.x + s * nx, block.y + s * ny, 1.2, "blockage")
        for s in np.arange(-half_m, half_m + 1e-9, 1.6)
    ]


def _hidden_rocks(mission: MissionMap, count: int, rng: np.random.Generator) -> list[Obstacle]:
    """Rocks near the middle of legs that are sure (never blocked), away from the nodes."""
    sure = [k for k in mission.legs if mission.p_block.get(k, 0.0) == 0.0]
    long = [
        k for k in sure if sum(math.dist(a, b) for a, b in itertools.pairwise(mission.legs[k])) > 60
    ]
    rocks: list[Obstacle] = []
    for _ in range(count if long else 0):
        leg = mission.legs[long[int(rng.integers(len(long)))]]
        x, y = point_along(leg, float(rng.uniform(0.3, 0.7)))
        x, y = x + rng.normal(0.0, 0.8), y + rng.normal(0.0, 0.8)
        if min(math.dist((x, y), n) for n in mission.nodes.values()) > 25.0:
            rocks.append(Obstacle(x, y, float(rng.uniform(1.5, 3.0)), "rock"))
    return rocks


@dataclass(frozen=True)
class Obstacle:
    x: float
    y: float
    radius_m: float
    kind: str = "rock"

    def contains(self, p: Point) -> bool:
        return math.dist(p, (self.x, self.y)) < self.radius_m


@dataclass(frozen=True)
class DegradedZone:
    """A circle where fixes are poor: `quality` 0 means no fix at all."""

    x: float
    y: float
    radius_m: float
    sigma_m: float = 8.0
    quality: int = 1
    hdop: float = 9.0


@dataclass
class World:
    mission: MissionMap
    open_edges: dict[str, bool]  # the truth for every stochastic edge
    obstacles: list[Obstacle] = field(default_factory=list)
    degraded: list[DegradedZone] = field(default_factory=list)
    drift_mps: Point = (0.0, 0.0)
    gps_sigma_m: float = 1.0
    gps_outages: list[tuple[float, float]] = field(default_factory=list)  # (from, to) sim s

    def gps_silent(self, t: float) -> bool:
        """Is the receiver silent at simulated time `t` (an outage: no sentence at all)?"""
        return any(a <= t < b for a, b in self.gps_outages)

    @classmethod
    def sample(
        cls,
        mission: MissionMap,
        seed: int,
        *,
        states: dict[str, bool] | None = None,
        drift_mps: Point = (0.0, 0.0),
        degraded: list[DegradedZone] | None = None,
        hidden_rocks: int = 0,
        walls: bool = False,
    ) -> World:
        """The truth for a seed. `hidden_rocks` puts rocks the satellite never saw near the
        middle of sure legs; `walls` closes a blocked passage with a line of rocks across it
        (a local planner cannot slip round it, as it could round a single obstacle)."""
        rng = np.random.default_rng(seed)
        truth = {
            key: bool(rng.random() >= p) for key, p in sorted(mission.p_block.items()) if p > 0
        }
        truth.update(states or {})
        obstacles: list[Obstacle] = []
        for key, is_open in truth.items():
            if not is_open:
                block = _blockage(mission, key)
                obstacles += _wall(mission, key, block) if walls else [block]
        hidden = _hidden_rocks(mission, hidden_rocks, np.random.default_rng([seed, 11]))
        return cls(mission, truth, obstacles + hidden, list(degraded or []), drift_mps)

    def blocked(self, p: Point, heading: float = 0.0, hull: Hull | None = None) -> bool:
        """Does anything solid lie at `p` (under the hull there, when one is given)?"""
        return solid_at(self.obstacles, p, heading, hull)

    def gps(self, p: Point, heading: float, speed: float, rng: np.random.Generator) -> Fix:
        sigma, quality, hdop = self.gps_sigma_m, 1, 1.0
        for zone in self.degraded:
            if math.dist(p, (zone.x, zone.y)) < zone.radius_m:
                sigma, quality, hdop = zone.sigma_m, zone.quality, zone.hdop
        nx, ny = rng.normal(0.0, sigma, 2)
        return Fix(p[0] + nx, p[1] + ny, quality, hdop, heading, speed)


def solid_at(
    obstacles: list[Obstacle], p: Point, heading: float = 0.0, hull: Hull | None = None
) -> bool:
    """Does any of the obstacles lie at `p`, or under the hull centred there?"""
    if hull is None:
        return any(o.contains(p) for o in obstacles)
    reach = hull.radius_m
    near = [
        o
        for o in obstacles
        if abs(o.x - p[0]) < o.radius_m + reach and abs(o.y - p[1]) < o.radius_m + reach
    ]
    return hull.nearest_m(p[0], p[1], heading, near) < 0.0


class Water(Protocol):
    """What a hull meets: a current, and whether anything solid lies somewhere."""

    @property
    def drift_mps(self) -> Point: ...

    def blocked(self, p: Point, heading: float = 0.0, hull: Hull | None = None) -> bool: ...


@dataclass
class Boat:
    """Unicycle with first-order surge (thrust against quadratic drag) and a turn-rate limit."""

    x: float
    y: float
    heading: float = 0.0
    speed: float = 0.0
    top_speed_mps: float = 1.2
    max_turn_rate: float = 0.6  # rad/s
    thrust_gain: float = 0.8  # 1/s: how fast surge follows the command
    hull: Hull = field(default_factory=Hull)

    def step(self, speed_cmd: float, turn_cmd: float, dt: float, world: Water) -> bool:
        """Advance `dt` seconds; False when an obstacle stopped the boat."""
        speed_cmd = min(max(speed_cmd, -0.5), self.top_speed_mps)
        # Thrust towards the commanded speed against drag that grows with the speed squared.
        drag = 0.3 * self.speed * abs(self.speed) / self.top_speed_mps
        self.speed += (self.thrust_gain * (speed_cmd - self.speed) - drag * 0.1) * dt
        self.speed = min(max(self.speed, -0.5), self.top_speed_mps)
        heading = self.heading + min(max(turn_cmd, -self.max_turn_rate), self.max_turn_rate) * dt
        vx = self.speed * math.cos(heading) + world.drift_mps[0]
        vy = self.speed * math.sin(heading) + world.drift_mps[1]
        nxt = (self.x + vx * dt, self.y + vy * dt)
        if world.blocked(nxt, heading, self.hull):
            # Whatever stops the hull also holds it against the current: under its own
            # thrust it may still move off (backing away); else it neither moves nor swings.
            own = (
                self.x + self.speed * math.cos(heading) * dt,
                self.y + self.speed * math.sin(heading) * dt,
            )
            if self.speed >= 0 or world.blocked(own, heading, self.hull):
                self.speed = 0.0
                if not world.blocked((self.x, self.y), heading, self.hull):
                    self.heading = heading  # it may still pivot away from it
                return False
            nxt = own
        self.x, self.y, self.heading = nxt[0], nxt[1], heading
        return True
