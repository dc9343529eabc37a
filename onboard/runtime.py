"""The boat's executor node over Zenoh, here sailing the simulated lake (`--role all`).

The node runs the executor against the simulator on a clock `speedup` times faster than the
wall's, publishes the execution state (and the global path) on the boat's keys, answers
history queries so that a laptop or server that lost the link catches up, and applies
operator commands whose Ed25519 signature verifies against the pinned server key. Nothing
here needs the link to go on: the policy comes from the cached package, the state from the
state file.

The simulated lake outlives the boat's computer: the boat's pose and the simulated time are
kept in a file beside the execution state, so a kill -9 of this process finds the boat where
it was, as a real reboot would. The states sent are appended to `history.jsonl` there too, so
a restarted boat still answers for the states it sent before the restart.

With `start_paused` the boat holds at the start until an operator's signed "resume": the
go-ahead once the crew is clear.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh
from pydantic import ValidationError

from onboard.executor.arrival import Fix
from onboard.executor.core import ExecutorConfig
from onboard.executor.mission import MissionMap
from onboard.executor.state import StateStore
from onboard.rate import RateLoop
from onboard.recorder import Recorder
from onboard.sim.run import Simulation
from onboard.sim.world import Boat, World
from onboard.topics import TOPICS
from onboard.uplink import RestUplink
from shared.messages import GlobalPath, GpsFix, OperatorCommand
from shared.signing import CommandVerifier
from shared.zenoh_link import zenoh_config

__all__ = ["BoatRuntime", "RuntimeOptions"]

log = logging.getLogger(__name__)
HISTORY = 20_000  # states kept for catch-up queries


@dataclass(frozen=True)
class RuntimeOptions:
    state_dir: Path
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    mode: str = "router"
    command_key: str | None = None
    seed: int = 0
    speedup: float = 1.0
    sample_hold_s: float = 60.0
    publish_hz: float = 2.0
    linger_s: float = 2.0
    server_url: str | None = None  # states also go here over REST (a boat token)
    token: str | None = None
    log_dir: Path | None = None  # MCAP logs of every topic
    start_paused: bool = False  # hold at the start until a signed "resume" (the operator's go)


class BoatRuntime:
    def __init__(self, package: dict[str, Any], options: RuntimeOptions) -> None:
        self.options = options
        execution = package["execution"]
        self.boat, self.execution_id = str(execution["boat"]), int(execution["id"])
        mission = MissionMap.build(package["instance"], package.get("graph"))
        world = World.sample(mission, options.seed)
        options.state_dir.mkdir(parents=True, exist_ok=True)
        self.pose_file = options.state_dir / "sim_pose.json"
        boat, sim_t = self._load_pose()
        self.sim = Simulation(
            package["policy"],
            mission,
            world,
            seed=options.seed,
            config=ExecutorConfig(sample_hold_s=options.sample_hold_s),
            store=StateStore(options.state_dir / "execution.json"),
            boat=boat,
        )
        self.sim.t = sim_t
        if options.start_paused and not self.sim.executor.resumed:
            self.sim.executor.memory.paused = True
        self.verifier = CommandVerifier(options.command_key) if options.command_key else None
        self.commands: queue.Queue[OperatorCommand] = queue.Queue()
        self.rejected = 0
        self.history_file = options.state_dir / "history.jsonl"
        self.history = self._load_history() if self.sim.executor.resumed else OrderedDict()
        self._history_out = open(self.history_file, "ab" if self.history else "wb")  # noqa: SIM115
        if self.history:
            self._history_out.write(b"\n")  # ends a line a kill -9 may have torn
        self.session = zenoh.open(
            zenoh_config(list(options.listen), list(options.connect), options.mode)
        )
        keys = {name: t.expr(self.boat, self.execution_id) for name, t in TOPICS.items()}
        self.state_pub = self.session.declare_publisher(keys["state"])
        self.path_pub = self.session.declare_publisher(keys["global_path"])
        self.command_sub = self.session.declare_subscriber(keys["command"], self._on_command)
        self.history_q = self.session.declare_queryable(keys["history"], self._on_history)
        self.recorder = Recorder(options.log_dir) if options.log_dir is not None else None
        if self.recorder is not None:
            self.sim.on_fix = self._record_fix
        self.uplink = (
            RestUplink(options.server_url, options.token or "", self.execution_id)
            if options.server_url
            else None
        )

    def _load_pose(self) -> tuple[Boat | None, float]:
        if not self.pose_file.exists():
            return None, 0.0
        pose = json.loads(self.pose_file.read_text(encoding="utf-8"))
        return Boat(pose["x"], pose["y"], pose["heading"], pose["speed"]), float(pose["t"])

    def _load_history(self) -> OrderedDict[int, bytes]:
        """The states sent before a restart (a torn last line from a kill -9 is skipped)."""
        history: OrderedDict[int, bytes] = OrderedDict()
        if not self.history_file.exists():
            return history
        with open(self.history_file, "rb") as f:
            for line in f:
                try:
                    seq = int(json.loads(line)["seq"])
                except (ValueError, KeyError, TypeError):
                    continue
                history[seq] = line.rstrip(b"\n")
                while len(history) > HISTORY:
                    history.popitem(last=False)
        return history

    def _save_pose(self) -> None:
        b = self.sim.boat
        tmp = self.pose_file.with_name(f".{self.pose_file.name}.tmp")
        pose = {"x": b.x, "y": b.y, "heading": b.heading, "speed": b.speed, "t": self.sim.t}
        tmp.write_text(json.dumps(pose), encoding="utf-8")
        os.replace(tmp, self.pose_file)

    def _record_fix(self, fix: Fix, t: float) -> None:
        assert self.recorder is not None
        message = GpsFix(
            time_s=t,
            x_m=fix.x,
            y_m=fix.y,
            quality=fix.quality,
            hdop=fix.hdop,
            heading_rad=fix.heading_rad,
            speed_mps=fix.speed_mps,
        )
        self.recorder.write("gps", message, t)

    # Zenoh callbacks (other threads): parse, check, hand over.

    def _on_command(self, sample: Any) -> None:
        try:
            command = OperatorCommand.model_validate_json(sample.payload.to_bytes())
        except ValidationError as exc:
            self.rejected += 1
            log.warning("dropped a malformed command: %s", exc)
            return
        if self.verifier is None or not self.verifier.verify(command):
            self.rejected += 1
            log.warning("dropped command %s: its signature does not verify", command.id)
            return
        if command.execution_id != self.execution_id:
            self.rejected += 1
            return
        self.commands.put(command)

    def _on_history(self, query: Any) -> None:
        after = int(query.parameters.get("after_seq") or -1)
        for seq, payload in list(self.history.items()):
            if seq > after:
                query.reply(str(query.key_expr), payload)

    # The loop

    def _publish(self) -> None:
        health = {
            "executor": "ok",
            "gps": f"quality {self.sim.last_fix.quality}",
            "commands": f"{self.rejected} rejected",
        }
        state = self.sim.executor.state(self.sim.last_fix, _utc(self.sim.t), health)
        payload = state.model_dump_json().encode()
        self.history[state.seq] = payload
        while len(self.history) > HISTORY:
            self.history.popitem(last=False)
        self._history_out.write(payload + b"\n")
        self._history_out.flush()
        self.state_pub.put(payload)
        if self.recorder is not None:
            self.recorder.write("state", state, self.sim.t)
        if self.uplink is not None:
            self.uplink.send(state)
        frame = self.sim.mission.frame
        g = self.sim.guidance
        points = [frame.to_lonlat(*p) for p in g.path] if frame is not None else []
        path = GlobalPath(mode=g.mode, points_lonlat=points, speed_mps=g.speed_mps)
        self.path_pub.put(path.model_dump_json().encode())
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
                while not self.commands.empty():
                    command = self.commands.get()
                    if self.recorder is not None:
                        self.recorder.write("command", command, self.sim.t)
                    self.sim.executor.apply(command)
                target = sim_start + wall * self.options.speedup
                while self.sim.t < target and not self.sim.executor.done:
                    self.sim.step()
                if wall >= next_publish:
                    self._publish()
                    next_publish = wall + 1.0 / self.options.publish_hz
            self._publish()
            time.sleep(self.options.linger_s)  # let monitors catch up before going quiet
        finally:
            self.close()
        outcome = self.sim.outcome(time.monotonic() - began).as_dict()
        return {**outcome, "max_lag_s": round(loop.max_lag_s, 4), "overruns": loop.overruns}

    def close(self) -> None:
        if self.uplink is not None:
            self.uplink.close()
        if self.recorder is not None:
            self.recorder.close()
        for entity in (self.history_q, self.command_sub, self.path_pub, self.state_pub):
            entity.undeclare()  # type: ignore[no-untyped-call]
        self.session.close()  # type: ignore[no-untyped-call]
        self._history_out.close()


def _utc(sim_t: float) -> Any:
    import datetime as dt

    return dt.datetime(2026, 6, 1, 9, 0, tzinfo=dt.UTC) + dt.timedelta(seconds=sim_t)
