"""The local stack driving whole missions in the simulator, in place of the path follower.

`LegAutonomy` gives each leg of the executor's guidance its stack (a narrow one on an
uncertain passage), over one occupancy grid. The simulated camera and Ping360 see the world's
obstacles: the rocks the satellite never saw, and what closes a blocked passage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from onboard.autonomy import LocalAutonomy
from onboard.executor.core import Guidance
from onboard.legs import LegAutonomy
from onboard.sim.sensors import SONAR_KINDS, CameraModel, SonarSweep, depth_under
from onboard.sim.sonar import ping360_scan
from onboard.sim.world import Boat, Obstacle, World

__all__ = ["LocalDriver", "sense"]


@dataclass
class LocalDriver:
    seed: int = 0
    camera: CameraModel = field(default_factory=CameraModel)
    sweep: SonarSweep = field(default_factory=SonarSweep)
    legs: LegAutonomy = field(init=False)
    steps: int = 0
    last_mode: str = "hold"  # the stack's last command: "stuck" when it gave up

    def __post_init__(self) -> None:
        # Simulated time: no wall-clock deadline, so a seed sails the same on any machine.
        self.legs = LegAutonomy(self.seed, deadline_s=math.inf)

    @property
    def stack(self) -> LocalAutonomy | None:
        return self.legs.stack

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
        stack = self.legs.for_guidance(guidance, phase)
        if stack is None:
            self.last_mode = "hold"
            return 0.0, 0.0
        self._sense(stack, boat, world, rng)
        command = stack.step((boat.x, boat.y, boat.heading), t, guidance.speed_mps)
        self.last_mode = command.mode
        self.steps += 1
        return command.speed_mps, command.turn_rps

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
