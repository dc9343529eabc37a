"""The Atom PC's node (`voyageur onboard atom`): the executor and the local stack
on the boat's own GPS and the Jetson's perception, commanding the motor driver.

Ten times a second on the monotonic clock:

1. every NMEA sentence the GPS sent since the last step (UDP or serial) is read; each fix
   feeds the executor (arrival, the timers, the next decision), which names the global path;
2. the pose for the local stack is the GPS's, filtered (`onboard.local.pose.PoseFilter`): dead
   reckoning along the course and speed over ground between fixes, pulled a tenth of the
   way towards each good fix, so that a metre of GPS noise does not smear the occupancy grid
   or shake the controller; the
   heading is the compass's latest, carried on at its rate of turn (a heading a GPS epoch
   old, 0.2 s at a full turn, makes the controller weave);
3. the Jetson's waterline scans, sonar returns and soundings heard over Zenoh since the last
   step go into the grid, turned from the boat's frame into the lake's at the current pose;
4. the local stack (`onboard.local.legs`: one per leg, a narrow one on an uncertain passage) gives
   the command, published as a `ThrustCommand`. Without a fix for `gps_timeout_s` the boat is
   told to stop: the stack would steer on a stale pose. The motor driver stops the motors by
   itself when commands stop coming;
5. twice a second the execution state goes to the laptop, the server and the log, with the
   health of the GPS and of each of the Jetson's streams.

The execution state is saved at every transition; after a kill -9 or a battery change the
node resumes at the same decision with its timers (the grid is rebuilt from fresh
perception within seconds).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any

from pydantic import BaseModel, ValidationError
from shapely.geometry import Point

from onboard.comms.link import BoatLink, LinkOptions
from onboard.executor.arrival import Fix
from onboard.executor.core import Executor, Guidance
from onboard.executor.fence import mission_fence
from onboard.executor.mission import MissionMap
from onboard.executor.state import StateStore
from onboard.hardware.gps import GpsPort
from onboard.hardware.mavlink import AutopilotError, AutopilotLink
from onboard.hardware.nmea import NmeaGps
from onboard.local.autonomy import Command, LocalAutonomy, Mode
from onboard.local.clock import ClockOffset, PoseHistory
from onboard.local.legs import ATOM_DEADLINE_S, LegAutonomy
from onboard.local.pose import PoseFilter
from onboard.nodes.autopilot_driver import AutopilotDriver
from onboard.rate import RateLoop
from shared.errors import ConfigError, PolicyError
from shared.messages import (
    GOOD_FIX_QUALITIES,
    DepthSounding,
    ExecutionPackage,
    SonarReturn,
    ThrustCommand,
    WaterlineScan,
)

__all__ = ["AtomNode", "AtomOptions"]

log = logging.getLogger(__name__)
PERCEPTION: dict[str, type[BaseModel]] = {
    "waterline": WaterlineScan,
    "sonar": SonarReturn,
    "depth": DepthSounding,
}


@dataclass(frozen=True)
class AtomOptions:
    gps: str | None  # udp:HOST:PORT to listen on, or /dev/ttyUSB0[:BAUD]; or the autopilot's
    link: LinkOptions
    autopilot: str | None = None  # MAVLink endpoint: the EKF's pose in, GUIDED set-points out
    autopilot_key: bytes | None = None  # MAVLink 2 signing
    autopilot_baud: int = 57600  # a serial endpoint's rate (boat.yaml's autopilot.baud)
    autopilot_timeout_s: float = 3.0  # no heartbeat this long: the autopilot is lost
    battery_wh: float | None = None  # the pack's capacity: with it, the battery failsafe
    wh_per_km: float = 15.0  # what a kilometre costs at cruise (a small ASV: 50 W at 1 m/s)
    battery_margin: float = 1.5  # the way home's energy times this...
    battery_floor: float = 0.15  # ...plus this share of the pack, never used
    executor: dict[str, Any] = field(default_factory=dict)  # overrides of the package's
    origin_lonlat: tuple[float, float] | None = None  # for instances in x, y metres
    control_hz: float = 10.0
    publish_hz: float = 2.0
    gps_timeout_s: float = 2.0
    silent_after_s: float = 2.0  # a perception stream unheard this long is reported silent
    planner_deadline_s: float = ATOM_DEADLINE_S  # of the 0.1 s period, the rare long search
    start_paused: bool = False
    linger_s: float = 2.0
    seed: int = 0


def _to_lake(
    points: list[tuple[float, float]], x: float, y: float, heading: float
) -> list[tuple[float, float]]:
    """Boat-frame points (x ahead, y to port) in the lake's frame at a pose."""
    c, s = math.cos(heading), math.sin(heading)
    return [(x + a * c - b * s, y + a * s + b * c) for a, b in points]


@dataclass
class _Heard:
    last: dict[str, float] = field(default_factory=dict)  # topic -> when last heard
    malformed: int = 0


class AtomNode:
    def __init__(self, package: ExecutionPackage, options: AtomOptions) -> None:
        self.options = options
        self.boat, self.execution_id = package.execution.boat, package.execution.id
        self.mission = MissionMap.from_package(package, options.origin_lonlat)
        if self.mission.frame is None:
            raise PolicyError(
                "the package's nodes are in x, y metres with no place on Earth, and GPS "
                "fixes are longitude and latitude: pass --origin LON,LAT (where x = y = 0)"
            )
        self.frame = self.mission.frame
        link = options.link
        self.executor = Executor(
            package.policy,
            self.mission,
            StateStore(link.state_dir / "execution.json"),
            package.executor.overridden(options.executor),
        )
        if options.start_paused and not self.executor.resumed:
            self.executor.memory.paused = True
        if (options.gps is None) == (options.autopilot is None):
            raise ConfigError(
                "give the boat's position source: --gps (NMEA) or --autopilot (MAVLink), one"
            )
        # A bad address fails before the Zenoh link opens.
        self.gps_port = GpsPort(options.gps) if options.gps is not None else None
        self.autopilot = (
            AutopilotLink(options.autopilot, baud=options.autopilot_baud, key=options.autopilot_key)
            if options.autopilot is not None
            else None
        )
        self._positions = 0
        self.fence = mission_fence(self.mission)  # the waterways + 30 m, local metres
        self._battery_checked_t = -math.inf
        self.link = BoatLink(
            self.boat,
            self.execution_id,
            link,
            resumed=self.executor.resumed,
            record={**PERCEPTION, "thrust": ThrustCommand},
        )
        self.driver = (
            AutopilotDriver(
                self.autopilot,
                self.executor,
                self.fence,
                self.frame,
                self.link.record_event,
                timeout_s=options.autopilot_timeout_s,
            )
            if self.autopilot is not None
            else None
        )
        self.heard = _Heard()
        self.jetson_clock = ClockOffset()  # the Jetson's stamps on this clock
        self.poses = PoseHistory()  # where the boat was when each was taken
        self.perception_age_s: float | None = None
        self.channels = {topic: self.link.channel(topic, 256) for topic in PERCEPTION}
        self.thrust_pub = self.link.publisher("thrust")
        self.nmea = NmeaGps(self.frame)
        self.pose = PoseFilter()
        self.legs = LegAutonomy(options.seed, deadline_s=options.planner_deadline_s)
        self.last_fix: Fix | None = None
        self.last_fix_t = -math.inf
        self.guidance = Guidance("hold", [(0.0, 0.0)])
        self.command = Command(0.0, 0.0, Mode.HOLD)
        self.fixes = 0
        self.thrusts = 0

    def _drain(self) -> list[tuple[str, BaseModel]]:
        """What the Jetson published since the last step (at most the last 256 of each)."""
        out: list[tuple[str, BaseModel]] = []
        for topic, channel in self.channels.items():
            schema = PERCEPTION[topic]
            while (sample := channel.try_recv()) is not None:
                try:
                    out.append((topic, schema.model_validate_json(sample.payload.to_bytes())))
                except ValidationError:
                    self.heard.malformed += 1
        return out

    # The control step

    def _read_gps(self, now: float) -> None:
        if self.autopilot is not None:
            heard = self._read_autopilot(now)
        else:
            assert self.gps_port is not None
            headings = self.nmea.headings
            heard = False
            for line in self.gps_port.lines():
                fix = self.nmea.feed(line)
                if fix is not None:
                    heard = True
                    self._take_fix(fix, now)
            if self.nmea.headings != headings:
                self.pose.compass(self.nmea.heading_rad, now)
        if not heard and self.pose.ready and now - self.last_fix_t > self.options.gps_timeout_s:
            # Silence: time passes for the executor too (its watchdog), with no fix to count.
            self.guidance = self.executor.update(None, now)

    def _read_autopilot(self, now: float) -> bool:
        """The autopilot's EKF as the fix: its position, its heading for the compass."""
        assert self.autopilot is not None
        state = self.autopilot.state()
        if state.positions == self._positions or state.lon is None or state.lat is None:
            return False
        self._positions = state.positions
        x, y = self.frame.to_xy(state.lon, state.lat)
        heading = math.radians(90.0 - (state.heading_deg or 0.0))  # compass -> the lake's
        good = state.fix_type >= 3
        fix = Fix(
            x if good else math.nan,
            y if good else math.nan,
            1 if good else 0,
            state.hdop if state.hdop is not None else 99.0,
            heading,
            state.speed_mps or 0.0,
        )
        self._take_fix(fix, now)
        self.pose.compass(heading, now)
        return True

    def _take_fix(self, fix: Fix, now: float) -> None:
        measured = fix.quality in GOOD_FIX_QUALITIES and not math.isnan(fix.x)
        if not self.pose.ready and not measured:
            return  # no position yet since boot: nothing to steer by
        if not measured:  # the executor hears where we reckon we are, marked no fix
            fix = Fix(self.pose.x, self.pose.y, 0, 99.0, fix.heading_rad, fix.speed_mps)
        self.guidance = self.executor.update(fix, now)
        verdict = self.executor.last_verdict
        if verdict in ("good", "poor"):  # a position, however poor (trees): steer on
            self.last_fix_t = now
            self.pose.correct(fix, verdict == "good", reversing=self.command.speed_mps < 0)
        self.fixes += 1
        self.last_fix = fix
        self.link.record_fix(fix, now)

    def _perceive(self, stack: LocalAutonomy, now: float) -> None:
        """The Jetson's messages into the grid, each at the pose the boat had when it was
        taken: its stamp on this clock (`onboard.local.clock`), the pose then."""
        for topic, message in self._drain():
            self.heard.last[topic] = now
            if self.link.recorder is not None:
                self.link.recorder.write(topic, message, now)
            assert isinstance(message, WaterlineScan | SonarReturn | DepthSounding)
            self.jetson_clock.observe(message.time_s, now)
            taken = self.jetson_clock.to_local(message.time_s, now)
            self.perception_age_s = now - taken
            x, y, heading = self.poses.at(taken) or (self.pose.x, self.pose.y, self.pose.heading)
            pose = (x, y, heading)
            if isinstance(message, WaterlineScan):
                stack.observe_camera(
                    (x, y),
                    _to_lake(message.obstacle_points_m, *pose),
                    _to_lake(message.free_points_m, *pose),
                )
            elif isinstance(message, SonarReturn):
                stack.observe_sonar_return(
                    (x, y), heading, message.angle_rad, message.obstacle_range_m, message.clear_to_m
                )
            elif isinstance(message, DepthSounding) and message.depth_m is not None:
                stack.observe_depth(message.depth_m)

    def step(self, now: float, dt: float) -> ThrustCommand:
        self.pose.predict(dt)
        self._read_gps(now)
        for command in self.link.pending_commands(now):
            self.executor.apply(command)
            if command.command == "estop" and self.driver is not None:
                self.driver.estop()
            if self.last_fix is not None:
                self.guidance = self.executor.guidance(self.last_fix)
        phase = self.executor.memory.phase
        stack = self.legs.for_guidance(self.guidance, phase)
        grid_owner = stack or self.legs.stack
        if self.pose.ready:
            self.poses.add(now, self.pose.x, self.pose.y, self.pose.heading)
        if grid_owner is not None and self.pose.ready:
            grid_owner.estimate_pulled(*self.pose.take_pull())
            self._perceive(grid_owner, now)
        else:
            for topic, _ in self._drain():  # nothing to map it into yet; heard all the same
                self.heard.last[topic] = now
        if now - self.last_fix_t > self.options.gps_timeout_s or stack is None:
            self.command = Command(0.0, 0.0, Mode.STOP if self.executor.done else Mode.HOLD)
        else:
            pose = (self.pose.x, self.pose.y, self.pose.heading)
            self.command = stack.step(pose, now, self.guidance.speed_mps)
            if self.command.mode == "stuck" and self.executor.local_stack_stuck():
                log.info("the local stack is stuck on the attempt: the passage is blocked")
                self.link.record_event("stuck", now)
                if self.last_fix is not None:
                    self.guidance = self.executor.guidance(self.last_fix)
        thrust = ThrustCommand(
            time_s=now,
            speed_mps=self.command.speed_mps,
            turn_rps=max(-3.0, min(3.0, self.command.turn_rps)),
            mode=self.command.mode,
        )
        if self.driver is not None:
            self._check_battery(now)
            outside = self.pose.ready and not self.fence.contains(Point(self.pose.x, self.pose.y))
            self.driver.drive(thrust.speed_mps, thrust.turn_rps, now, outside, self.executor.done)
        else:
            self.thrust_pub.put(thrust.model_dump_json().encode())
        if self.link.recorder is not None:
            self.link.recorder.write("thrust", thrust, now)
        self.thrusts += 1
        return thrust

    def _check_battery(self, now: float) -> None:
        """Home by the way known open, the targets left skipped, once the battery holds less
        than the way home needs (with its margin) on top of the floor."""
        assert self.autopilot is not None
        percent = self.autopilot.state().battery_percent
        capacity = self.options.battery_wh
        if capacity is None or percent is None or not self.pose.ready:
            return
        if now - self._battery_checked_t < 1.0:
            return  # the battery is reported once a second; the way home changes slowly
        self._battery_checked_t = now
        if self.executor.memory.phase in ("homing", "done"):
            return
        km = self.executor.way_home_m((self.pose.x, self.pose.y)) / 1000.0
        needed = km * self.options.wh_per_km * self.options.battery_margin
        needed += self.options.battery_floor * capacity
        left = capacity * percent / 100.0
        if left < needed:
            why = (
                f"battery {percent} % ({left:.0f} Wh) is below what the way home needs "
                f"({km:.2f} km: {needed:.0f} Wh with the reserve)"
            )
            if self.executor.battery_low(why):
                self.link.record_event("battery", now, f"{percent} %")
                if self.last_fix is not None:
                    self.guidance = self.executor.guidance(self.last_fix)

    def health(self, now: float) -> dict[str, str]:
        fix = self.last_fix
        age = now - self.last_fix_t
        gps = (
            "no fix yet"
            if fix is None
            else f"lost {age:.0f} s"
            if age > self.options.gps_timeout_s
            else f"quality {fix.quality}"
        )
        if self.executor.gate.rejected:
            gps += f", {self.executor.gate.rejected} outliers rejected"
        out = {
            **self.executor.health(),
            "gps": gps,
            **({"autopilot": self.driver.health()} if self.driver is not None else {}),
            "local": self.command.mode,
            **(
                {"perception_age": f"{self.perception_age_s * 1000:.0f} ms"}
                if self.perception_age_s is not None
                else {}
            ),
            "commands": f"{self.link.rejected} rejected",
        }
        for topic in PERCEPTION:
            heard = self.heard.last.get(topic)
            out[topic] = (
                "never heard"
                if heard is None
                else "ok"
                if now - heard <= self.options.silent_after_s
                else f"silent {now - heard:.0f} s"
            )
        return out

    def _publish(self, now: float) -> None:
        if self.last_fix is None:
            return  # nothing to say yet: no position
        import datetime as dt

        state = self.executor.state(self.last_fix, dt.datetime.now(dt.UTC), self.health(now))
        self.link.publish(state, self.guidance, self.frame, now)

    def run(self, max_wall_s: float | None = None) -> dict[str, Any]:
        """Sail until the mission is done (or `max_wall_s`, or Ctrl-C); what happened."""
        began = time.monotonic()
        loop = RateLoop(self.options.control_hz)
        next_publish, last = 0.0, None
        try:
            while not self.executor.done:
                loop.wait()
                now = time.monotonic() - began
                if max_wall_s is not None and now > max_wall_s:
                    break
                self.step(now, 0.0 if last is None else now - last)
                last = now
                if now >= next_publish:
                    self._publish(now)
                    next_publish = now + 1.0 / self.options.publish_hz
            if self.executor.done:
                now = time.monotonic() - began
                self.step(now, 0.0)  # the motors' last order: stop
                self._publish(now)
                time.sleep(self.options.linger_s)  # let monitors catch up before going quiet
        except KeyboardInterrupt:
            pass
        finally:
            self.close()
        mem = self.executor.memory
        return {
            "status": "done" if self.executor.done else "stopped",
            "targets_visited": len(mem.visited),
            "route": list(mem.route),
            "edge_states": dict(mem.edge_states),
            "distance_m": round(mem.distance_m, 1),
            "fixes": self.fixes,
            "bad_sentences": self.nmea.bad,
            "thrust_commands": self.thrusts,
            "perception_heard": {t: t in self.heard.last for t in PERCEPTION},
            "malformed_perception": self.heard.malformed,
            "commands_rejected": self.link.rejected,
            "legs": self.legs.legs,
            "max_lag_s": round(loop.max_lag_s, 4),
            "overruns": loop.overruns,
            "wall_s": round(time.monotonic() - began, 1),
        }

    def close(self) -> None:
        if self.gps_port is not None:
            self.gps_port.close()
        if self.autopilot is not None:
            if self.autopilot.state().heartbeat_age_s() < self.options.autopilot_timeout_s:
                try:
                    self.autopilot.loiter()  # leaving the boat: it holds, unless a pilot has it
                except AutopilotError as exc:
                    log.warning("autopilot: %s", exc)
            self.autopilot.close()
        self.link.close()
