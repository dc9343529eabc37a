"""The boat's executor node over Zenoh, here sailing the simulated lake (`voyageur onboard sim`).

The node runs the executor against the simulator on a clock `speedup` times faster than the
wall's, publishes the execution state (and the global path) on the boat's keys, answers
history queries so that a laptop or server that lost the link catches up, and applies
operator commands whose Ed25519 signature verifies against the pinned server key. Nothing
here needs the link to go on: the policy comes from the cached package, the state from the
state file.

The link (states, history, signed commands, logs, REST) is `onboard.comms.link.BoatLink`, the same
as the Atom PC's (`onboard.nodes.atom`). The simulated lake outlives the boat's computer: the boat's
pose and the simulated time are kept in a file beside the execution state, so a kill -9 of
this process finds the boat where it was, as a real reboot would.

With `start_paused` the boat holds at the start until an operator's signed "resume": the
go-ahead once the crew is clear.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from onboard.comms.link import BoatLink, LinkOptions
from onboard.executor.mission import MissionMap
from onboard.executor.state import StateStore
from onboard.rate import RateLoop
from onboard.sim.run import Simulation, sim_clock_utc
from onboard.sim.world import Boat, World
from shared.errors import PolicyError
from shared.messages import ExecutionPackage

__all__ = ["BoatRuntime", "RuntimeOptions"]


@dataclass(frozen=True)
class RuntimeOptions:
    link: LinkOptions  # the same link as the Atom's: states, history, commands, logs, REST
    seed: int = 0
    speedup: float = 1.0
    executor: dict[str, Any] = field(default_factory=dict)  # overrides of the package's
    origin_lonlat: tuple[float, float] | None = None  # for packages in x, y metres
    publish_hz: float = 2.0
    linger_s: float = 2.0
    start_paused: bool = False  # hold at the start until a signed "resume" (the operator's go)
    local_stack: bool = False  # the grid, Lateral BIT* and the MPC, not the path follower
    hidden_rocks: int = 0  # rocks the satellite never saw, for the local stack to meet

    @property
    def state_dir(self) -> Path:
        return self.link.state_dir


class BoatRuntime:
    def __init__(self, package: ExecutionPackage, options: RuntimeOptions) -> None:
        self.options = options
        self.boat, self.execution_id = package.execution.boat, package.execution.id
        mission = MissionMap.from_package(package, options.origin_lonlat)
        if mission.frame is None:
            raise PolicyError(
                "the package's nodes are in x, y metres with no place on Earth, so its states "
                "could not say where the boat is: pass --origin LON,LAT (where x = y = 0)"
            )
        world = World.sample(
            mission, options.seed, hidden_rocks=options.hidden_rocks, walls=options.local_stack
        )
        options.state_dir.mkdir(parents=True, exist_ok=True)
        self.pose_file = options.state_dir / "sim_pose.json"
        boat, sim_t = self._load_pose()
        self.sim = Simulation(
            package.policy,
            mission,
            world,
            seed=options.seed,
            config=package.executor.overridden(options.executor),
            store=StateStore(options.state_dir / "execution.json"),
            boat=boat,
            local_stack=options.local_stack,
        )
        self.sim.t = sim_t
        if options.start_paused and not self.sim.executor.resumed:
            self.sim.executor.memory.paused = True
        self.link = BoatLink(
            self.boat, self.execution_id, options.link, resumed=self.sim.executor.resumed
        )
        if self.link.recorder is not None:
            self.sim.on_fix = self.link.record_fix

    @property
    def rejected(self) -> int:
        return self.link.rejected

    def _load_pose(self) -> tuple[Boat | None, float]:
        if not self.pose_file.exists():
            return None, 0.0
        pose = json.loads(self.pose_file.read_text(encoding="utf-8"))
        return Boat(pose["x"], pose["y"], pose["heading"], pose["speed"]), float(pose["t"])

    def _save_pose(self) -> None:
        b = self.sim.boat
        tmp = self.pose_file.with_name(f".{self.pose_file.name}.tmp")
        pose = {"x": b.x, "y": b.y, "heading": b.heading, "speed": b.speed, "t": self.sim.t}
        tmp.write_text(json.dumps(pose), encoding="utf-8")
        os.replace(tmp, self.pose_file)

    # The loop

    def _publish(self) -> None:
        health = {
            "gps": f"quality {self.sim.last_fix.quality}",
            "commands": f"{self.link.rejected} rejected",
        }
        state = self.sim.executor.state(
            self.sim.last_fix, sim_clock_utc(self.sim.t), health, self.options.speedup
        )
        self.link.publish(state, self.sim.guidance, self.sim.mission.frame, self.sim.t)
        self._save_pose()

    def run(self, max_wall_s: float | None = None) -> dict[str, Any]:
        """Sail until the mission is done (or `max_wall_s` passes); the outcome."""
        began = time.monotonic()
        sim_start = self.sim.t
        loop = RateLoop(20.0)
        next_publish = 0.0
        try:
            while not self.sim.executor.done:
                loop.wait()
                wall = time.monotonic() - began
                if max_wall_s is not None and wall > max_wall_s:
                    break
                for command in self.link.pending_commands(self.sim.t):
                    self.sim.executor.apply(command)
                target = sim_start + wall * self.options.speedup
                budget = time.monotonic() + 0.25  # a simulation slower than asked still talks
                while (
                    self.sim.t < target and not self.sim.executor.done and time.monotonic() < budget
                ):
                    self.sim.step()
                if wall >= next_publish:
                    self._publish()
                    next_publish = wall + 1.0 / self.options.publish_hz
            self._publish()
            time.sleep(self.options.linger_s)  # let monitors catch up before going quiet
        finally:
            self.link.close()
        outcome = self.sim.outcome(time.monotonic() - began).as_dict()
        return {**outcome, "max_lag_s": round(loop.max_lag_s, 4), "overruns": loop.overruns}
