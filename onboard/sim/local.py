"""The local stack driving whole missions in the simulator, in place of the path follower.

The executor's guidance names a global path (the leg ahead, from the point nearest the boat);
each new leg gets a fresh Lateral BIT* along it, while the occupancy grid, which lives in the
world's frame, carries over. The simulated camera and Ping360 see the world's obstacles: the
rocks the satellite never saw, and what closes a blocked passage. On an uncertain passage
(`attempt`, and the `return` after a timeout) the stack keeps to a narrow corridor and does
not explore sideways: a strait is as wide as it is, and going round what blocks it is not
the local planner's call but the executor's timer's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from onboard.autonomy import AutonomyParameters, LocalAutonomy
from onboard.executor.core import Guidance
from onboard.planning.lateral_bit import LateralBITParameters
from onboard.sim.sensors import SONAR_KINDS, CameraModel, SonarSweep, depth_under
from onboard.sim.sonar import ping360_scan
from onboard.sim.world import Boat, Obstacle, World

__all__ = ["LocalDriver", "sense"]

# A strait: a narrow window, no exploring sideways, and a shut way searched again every 5 s.
STRAIT = AutonomyParameters(half_width_m=4.0, max_lateral_m=0.0, hold_after_s=5.0, replan_s=5.0)


@dataclass
class LocalDriver:
    seed: int = 0
    camera: CameraModel = field(default_factory=CameraModel)
    sweep: SonarSweep = field(default_factory=SonarSweep)
    stack: LocalAutonomy | None = None
    legs: int = 0
    steps: int = 0
    _leg_key: tuple[float, float, bool] | None = None

    def drive(
        self,
        guidance: Guidance,
        phase: str,
        boat: Boat,
        t: float,
        world: World,
        rng: np.random.Generator,
    ) -> tuple[float, float]:
        """Speed and turn-rate commands for this 0.1 s step."""
        if guidance.mode != "follow" or len(guidance.path) < 2:
            self._leg_key = None
            return 0.0, 0.0
        end = guidance.path[-1]
        narrow = phase in {"attempt", "return"}
        key = (round(end[0], 1), round(end[1], 1), narrow)
        if key != self._leg_key:
            self._new_leg(guidance.path, narrow)
            self._leg_key = key
        stack = self.stack
        assert stack is not None
        self._sense(stack, boat, world, rng)
        command = stack.step((boat.x, boat.y, boat.heading), t, guidance.speed_mps)
        self.steps += 1
        return command.speed_mps, command.turn_rps

    def _new_leg(self, path: list[tuple[float, float]], narrow: bool) -> None:
        old = self.stack
        self.stack = LocalAutonomy(
            list(path),
            STRAIT if narrow else AutonomyParameters(),
            # Simulated time: no wall-clock deadline, so a seed sails the same on any machine.
            planner_params=(
                LateralBITParameters(deadline_s=math.inf, first_batch=150, batch=100, max_batches=3)
                if narrow  # a window 8 m wide needs far fewer samples to be searched
                else LateralBITParameters(deadline_s=math.inf)
            ),
            seed=self.seed + self.legs,
        )
        if old is not None:
            self.stack.grid = old.grid  # the map of the water is not the leg's
        self.legs += 1

    def _sense(
        self, stack: LocalAutonomy, boat: Boat, world: World, rng: np.random.Generator
    ) -> None:
        here = (boat.x, boat.y)
        near = [o for o in world.obstacles if math.dist(here, (o.x, o.y)) < 30.0 + o.radius_m]
        sonar_seen = [o for o in near if o.kind in SONAR_KINDS]
        sense(stack, boat, near, sonar_seen, self.camera, self.sweep, rng, self.steps % 2 == 0)


def sense(
    stack: LocalAutonomy,
    boat: Boat,
    obstacles: list[Obstacle],
    sonar_seen: list[Obstacle],
    camera: CameraModel,
    sweep: SonarSweep,
    rng: np.random.Generator,
    camera_due: bool,
) -> None:
    """One 0.1 s step of the simulated sensors into the stack: the camera's waterline (when
    due, at 5 Hz), two Ping360 beams (20 Hz), the echosounder."""
    here = (boat.x, boat.y)
    if camera_due:
        hits, misses = camera.scan(boat.x, boat.y, boat.heading, obstacles, rng)
        stack.observe_camera(here, hits, misses)
    for _ in range(2):
        angle = sweep.next_angle()
        profile = ping360_scan(boat.x, boat.y, boat.heading + angle, sonar_seen, rng)
        stack.observe_sonar(here, boat.heading, angle, profile, sweep.max_range_m)
    stack.observe_depth(depth_under(boat.x, boat.y, obstacles))
