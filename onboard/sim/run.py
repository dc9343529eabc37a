"""Whole missions in the simulator, on a simulated clock, deterministic for a seed.

The executor, a local planner and a controller run exactly as on the boat; the world stands
in for the water, the motors and the GPS. A step is 0.1 s of boat time; GPS comes at 5 Hz;
the simulated clock runs as fast as the computer allows.
"""

from __future__ import annotations

import datetime as dt
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from onboard.executor.arrival import Fix
from onboard.executor.core import Executor
from onboard.executor.mission import MissionMap, Point, distance_to_polyline
from onboard.executor.state import StateStore
from onboard.sim.follower import PassThroughPlanner, Pose, PurePursuit
from onboard.sim.local import LocalDriver
from onboard.sim.world import Boat, World
from shared.messages import EdgePath, ExecutionState, ExecutorParameters
from shared.planning.instance import Instance
from shared.planning.policy import Policy

__all__ = ["SimOutcome", "Simulation", "sim_clock_utc", "simulate"]

STEP_S = 0.1
GPS_EVERY = 2  # steps: 5 Hz
STOP_SHORT_M = 3.0  # the path follower stops this far short of a blockage it sees


@dataclass
class SimOutcome:
    status: str  # "done" or "timeout"
    targets_visited: int
    targets_reachable: int
    edges: dict[str, dict[str, Any]]  # pair -> {truth, found}
    distance_m: float
    sim_time_s: float
    wall_time_s: float
    obstacle_contacts: int  # steps spent pressed against an obstacle
    route: list[str] = field(default_factory=list)
    collisions: int = 0  # separate times the hull met an obstacle
    max_off_path_m: float = 0.0  # the boat's farthest from the waterway of its leg
    trajectory: list[Point] = field(default_factory=list, repr=False)
    replans: list[dict[str, Any]] = field(default_factory=list)  # on board, in order

    @property
    def speed_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf

    @property
    def findings_correct(self) -> bool:
        return all(e["found"] in (None, e["truth"]) for e in self.edges.values())

    def as_dict(self) -> dict[str, Any]:
        return {
            "status": self.status,
            "targets_visited": self.targets_visited,
            "targets_reachable": self.targets_reachable,
            "edges": self.edges,
            "findings_correct": self.findings_correct,
            "distance_m": round(self.distance_m, 1),
            "sim_time_s": round(self.sim_time_s, 1),
            "wall_time_s": round(self.wall_time_s, 3),
            "speed_factor": round(self.speed_factor, 1),
            "obstacle_contacts": self.obstacle_contacts,
            "collisions": self.collisions,
            "max_off_path_m": round(self.max_off_path_m, 2),
            "route": self.route,
            "replans": self.replans,
        }


def sim_clock_utc(sim_t: float) -> dt.datetime:
    """The simulated clock as a date: seconds from 09:00 UTC on a summer morning."""
    return dt.datetime(2026, 6, 1, 9, 0, tzinfo=dt.UTC) + dt.timedelta(seconds=sim_t)


def _reachable_targets(mission: MissionMap, world: World) -> int:
    import networkx as nx

    g = nx.Graph()
    g.add_node(mission.start)
    for key in mission.legs:
        if world.open_edges.get(key, True):
            u, v = key.split("-", 1)
            g.add_edge(u, v)
    return sum(1 for t in mission.targets if t in g and nx.has_path(g, mission.start, t))


class Simulation:
    """A boat in a world with an executor; step it, or run it to the end."""

    def __init__(
        self,
        policy: Policy,
        mission: MissionMap,
        world: World,
        *,
        seed: int = 0,
        config: ExecutorParameters | None = None,
        store: StateStore | None = None,
        boat: Boat | None = None,
        local_stack: bool = False,
    ) -> None:
        self.mission, self.world = mission, world
        self.rng = np.random.default_rng([seed, 7])
        sx, sy = mission.nodes[mission.start]
        self.boat = boat or Boat(sx, sy)
        self.executor = Executor(policy, mission, store, config)
        self.planner = PassThroughPlanner()
        self.controller = PurePursuit()
        # The real local stack (grid, Lateral BIT*, MPC) in place of the path follower.
        self.local = LocalDriver(seed) if local_stack else None
        self._blockages = [o for o in world.obstacles if o.kind == "blockage"]
        self.t = 0.0
        self.steps = 0
        self.contacts = 0
        self.collisions = 0
        self._touching = False
        self.max_off_path_m = 0.0
        self.trajectory: list[Point] = [(self.boat.x, self.boat.y)]
        self.on_fix: Callable[[Fix, float], None] | None = None  # e.g. a recorder
        self.guidance = self.executor.guidance(world.gps((sx, sy), 0.0, 0.0, self.rng))
        self.last_fix = world.gps((sx, sy), 0.0, 0.0, self.rng)

    def step(self) -> None:
        b = self.boat
        if self.steps % GPS_EVERY == 0:
            if self.world.gps_silent(self.t):  # an outage: no sentence at all
                self.guidance = self.executor.update(None, self.t)
            else:
                self.last_fix = self.world.gps((b.x, b.y), b.heading, b.speed, self.rng)
                if self.on_fix is not None:
                    self.on_fix(self.last_fix, self.t)
                self.guidance = self.executor.update(self.last_fix, self.t)
        if self.local is not None:
            phase = self.executor.memory.phase
            speed, turn = self.local.drive(self.guidance, phase, b, self.t, self.world, self.rng)
            if self.local.last_mode == "stuck" and self.executor.local_stack_stuck():
                self.guidance = self.executor.guidance(self.last_fix)
        else:
            pose = Pose(b.x, b.y, b.heading, b.speed)
            path = self.planner.plan(self.guidance, pose)
            speed, turn = self.controller.command(path, pose, self.guidance.speed_mps)
            if speed > 0 and self._blockage_ahead(b):
                speed = 0.0  # seen: stop short of it, and let the timer decide
        touching = not b.step(speed, turn, STEP_S, self.world)
        if touching:
            self.contacts += 1
            self.collisions += not self._touching
        self._touching = touching
        self.t += STEP_S
        self.steps += 1
        if self.steps % 10 == 0:
            self.trajectory.append((b.x, b.y))
            leg = self.executor.current_leg()
            if leg is not None:
                off = distance_to_polyline((b.x, b.y), leg)
                self.max_off_path_m = max(self.max_off_path_m, off)

    def _blockage_ahead(self, b: Boat) -> bool:
        """What closes a blocked passage, within `STOP_SHORT_M` of the bow: the follower
        stands for a local stack that sees it (rocks the satellite missed it does not)."""
        reach = STOP_SHORT_M + b.hull.radius_m  # nothing farther can touch the hull ahead
        blockages = [
            o for o in self._blockages if math.hypot(o.x - b.x, o.y - b.y) - o.radius_m <= reach
        ]
        if not blockages:
            return False
        c, s = math.cos(b.heading), math.sin(b.heading)
        for ahead in (1.0, 2.0, STOP_SHORT_M):
            x, y = b.x + ahead * c, b.y + ahead * s
            if b.hull.nearest_m(x, y, b.heading, blockages) < 0.0:
                return True
        return False

    def state(self) -> ExecutionState:
        health = {"gps": "sim"}
        return self.executor.state(self.last_fix, sim_clock_utc(self.t), health)

    def run(
        self,
        max_sim_s: float = 72 * 3600,
        on_step: Callable[[Simulation], None] | None = None,
    ) -> SimOutcome:
        began = time.perf_counter()
        while not self.executor.done and self.t < max_sim_s:
            self.step()
            if on_step is not None:
                on_step(self)
        return self.outcome(time.perf_counter() - began)

    def outcome(self, wall_s: float) -> SimOutcome:
        mem = self.executor.memory
        edges = {
            key: {
                "truth": "traversable" if is_open else "blocked",
                "found": None
                if mem.edge_states.get(key, "ambiguous") == "ambiguous"
                else mem.edge_states[key],
                "by": mem.edge_evidence.get(key),
            }
            for key, is_open in self.world.open_edges.items()
        }
        return SimOutcome(
            status="done" if self.executor.done else "timeout",
            targets_visited=len(mem.visited),
            targets_reachable=_reachable_targets(self.mission, self.world),
            edges=edges,
            distance_m=mem.distance_m,
            sim_time_s=self.t,
            wall_time_s=wall_s,
            obstacle_contacts=self.contacts,
            collisions=self.collisions,
            max_off_path_m=self.max_off_path_m,
            route=list(mem.route),
            trajectory=list(self.trajectory),
            replans=[dict(r) for r in mem.replans],
        )


def simulate(
    policy: Policy,
    instance: Instance,
    paths: list[EdgePath] | None = None,
    *,
    seed: int = 0,
    states: dict[str, bool] | None = None,
    config: ExecutorParameters | None = None,
    store_path: str | Path | None = None,
) -> SimOutcome:
    """One mission: the world sampled from `seed` (or with `states` forced), run to the end."""
    mission = MissionMap.build(instance, paths or [])
    world = World.sample(mission, seed, states=states)
    store = StateStore(store_path) if store_path is not None else None
    return Simulation(policy, mission, world, seed=seed, config=config, store=store).run()
