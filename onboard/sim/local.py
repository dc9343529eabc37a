"""The local stack driving whole missions in the simulator, in place of the path follower.

`LegAutonomy` gives each leg of the executor's guidance its stack (a narrow one on an
uncertain passage), over one occupancy grid. The simulated camera and Ping360 see the world's
obstacles: the rocks the satellite never saw, and what closes a blocked passage. The stack
steers on the pose the boat's GPS and compass give through the Atom's filter, not on the
truth, and its searches keep the Atom's wall-clock deadline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from onboard.executor.core import Guidance
from onboard.local.autonomy import LocalAutonomy
from onboard.local.legs import ATOM_DEADLINE_S, LegAutonomy
from onboard.local.pose import SimulatedNavigation
from onboard.perception.sonar import SonarSweep
from onboard.sim.sensors import SONAR_KINDS, CameraModel, depth_under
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
    last_speed: float = 0.0

    def __post_init__(self) -> None:
        # The Atom's wall-clock deadline on each search: a busy computer sails as the boat's
        # would (a seed's run may differ between machines).
        self.legs = LegAutonomy(self.seed, deadline_s=ATOM_DEADLINE_S)
        self.navigation = SimulatedNavigation()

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
        reversing = self.last_speed < 0
        estimate = self.navigation.step(
            (boat.x, boat.y, boat.heading, boat.speed), t, 0.1, rng, reversing
        )
        stack = self.legs.for_guidance(guidance, phase)
        if stack is None:
            self.last_mode, self.last_speed = "hold", 0.0
            return 0.0, 0.0
        stack.estimate_pulled(*self.navigation.filter.take_pull())
        self._sense(stack, boat, estimate, world, rng)
        command = stack.step(estimate, t, guidance.speed_mps)
        self.last_speed = command.speed_mps
        self.last_mode = command.mode
        self.steps += 1
        return command.speed_mps, command.turn_rps

    def _sense(
        self,
        stack: LocalAutonomy,
        boat: Boat,
        estimate: tuple[float, float, float],
        world: World,
        rng: np.random.Generator,
    ) -> None:
        here = (boat.x, boat.y)
        near = [o for o in world.obstacles if math.dist(here, (o.x, o.y)) < 30.0 + o.radius_m]
        sonar_seen = [o for o in near if o.kind in SONAR_KINDS]
        due = self.steps % 2 == 0
        sense(stack, boat, estimate, near, sonar_seen, self.camera, self.sweep, rng, due)


def sense(
    stack: LocalAutonomy,
    boat: Boat,
    estimate: tuple[float, float, float],
    obstacles: list[Obstacle],
    sonar_seen: list[Obstacle],
    camera: CameraModel,
    sweep: SonarSweep,
    rng: np.random.Generator,
    camera_due: bool,
) -> None:
    """One 0.1 s step of the simulated sensors into the stack: the camera's waterline (when
    due, at 5 Hz), two Ping360 beams (20 Hz), the echosounder. The sensors see from the true
    hull; the stack places what they saw at the pose it believes (`estimate`), as on the
    boat, so GPS and compass errors smear the grid as they would."""
    ex, ey, eh = estimate
    turn = eh - boat.heading
    c, s = math.cos(turn), math.sin(turn)

    def placed(points: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        dx, dy = points[:, 0] - boat.x, points[:, 1] - boat.y
        return np.column_stack([ex + dx * c - dy * s, ey + dx * s + dy * c])

    if camera_due:
        hits, misses = camera.scan(boat.x, boat.y, boat.heading, obstacles, rng)
        stack.observe_camera((ex, ey), placed(hits), placed(misses))
    for _ in range(2):
        angle = sweep.next_angle()
        profile = ping360_scan(boat.x, boat.y, boat.heading + angle, sonar_seen, rng)
        stack.observe_sonar((ex, ey), eh, angle, profile, sweep.max_range_m)
    stack.observe_depth(depth_under(boat.x, boat.y, obstacles))
