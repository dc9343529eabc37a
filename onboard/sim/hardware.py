"""The boat's hardware, simulated, for the Atom PC's node to sail on (`voyageur sim hardware`).

Everything outside the Atom: the lake and the hull (the simulator's world and boat), the GPS
receiver sending NMEA 0183 over UDP (GGA, RMC and a compass's HDT, at 5 Hz, with the world's
noise and degraded zones), the motor driver obeying `ThrustCommand`s over Zenoh (and
stopping the motors when none came for half a second, as a real driver's watchdog does),
and, unless `jetson=False`, the Jetson's perception publishing waterline scans, sonar
returns and soundings from the simulated camera and Ping360 (through the same detector the
Jetson runs). So `voyageur onboard atom` runs here exactly as on the water: its own process, its own
clock, its GPS on a socket, its perception and its motors over Zenoh.
"""

from __future__ import annotations

import datetime as dt
import math
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pynmea2
import zenoh
from pydantic import ValidationError

from onboard.comms.topics import TOPICS
from onboard.executor.arrival import Fix
from onboard.executor.mission import MissionMap
from onboard.perception.sonar import SonarSweep, SonarTracker
from onboard.rate import RateLoop
from onboard.sim.sensors import SONAR_KINDS, CameraModel, depth_under
from onboard.sim.sonar import ping360_scan
from onboard.sim.world import Boat, Obstacle, World
from shared.errors import PolicyError
from shared.geo import LocalFrame
from shared.messages import (
    DepthSounding,
    ExecutionPackage,
    SonarReturn,
    ThrustCommand,
    WaterlineScan,
)
from shared.zenoh_link import ZenohTls, zenoh_config

__all__ = ["HardwareOptions", "SimulatedHardware", "nmea_epoch"]

STEP_S = 0.1
KNOT_MPS = 1852.0 / 3600.0


@dataclass(frozen=True)
class HardwareOptions:
    boat: str
    gps_to: str  # udp:HOST:PORT, where the Atom listens
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    mode: str = "peer"
    seed: int = 0
    hidden_rocks: int = 0
    obstacles: tuple[Obstacle, ...] = ()  # more rocks, in the mission's metres
    origin_lonlat: tuple[float, float] | None = None  # for instances in x, y metres
    jetson: bool = True
    watchdog_s: float = 0.5
    tls_dir: Path | None = None  # the boat's keys: the simulated hardware speaks as `jetson`


def _angle(value: float, degrees_width: int) -> str:
    """Degrees as NMEA's (d)ddmm.mmmm."""
    degrees = int(abs(value))
    minutes = (abs(value) - degrees) * 60.0
    return f"{degrees:0{degrees_width}d}{minutes:07.4f}"


def nmea_epoch(fix: Fix, frame: LocalFrame, when: dt.datetime) -> list[str]:
    """One receiver epoch as NMEA sentences: GGA, RMC and the compass's HDT."""
    stamp = when.strftime("%H%M%S.") + f"{when.microsecond // 10000:02d}"
    bow_deg = (90.0 - math.degrees(fix.heading_rad)) % 360.0
    hdt = str(pynmea2.HDT("HE", "HDT", (f"{bow_deg:.1f}", "T")))
    if fix.quality == 0 or math.isnan(fix.x):
        none = ("", "", "", "")
        gga = pynmea2.GGA("GP", "GGA", (stamp, *none, "0", "00", "", "", "M", "", "M", "", ""))
        rmc = pynmea2.RMC("GP", "RMC", (stamp, "V", *none, "", "", when.strftime("%d%m%y"), "", ""))
        return [str(gga), str(rmc), hdt]
    lon, lat = frame.to_lonlat(fix.x, fix.y)
    where = (_angle(lat, 2), "N" if lat >= 0 else "S", _angle(lon, 3), "E" if lon >= 0 else "W")
    gga = pynmea2.GGA(
        "GP",
        "GGA",
        (stamp, *where, str(fix.quality), "10", f"{fix.hdop:.1f}", "0.0", "M", "0.0", "M", "", ""),
    )
    course = bow_deg if fix.speed_mps >= 0 else (bow_deg + 180.0) % 360.0
    knots = f"{abs(fix.speed_mps) / KNOT_MPS:.2f}"
    rmc = pynmea2.RMC(
        "GP",
        "RMC",
        (stamp, "A", *where, knots, f"{course:.1f}", when.strftime("%d%m%y"), "", ""),
    )
    return [str(gga), str(rmc), hdt]


class SimulatedHardware:
    def __init__(self, package: ExecutionPackage, options: HardwareOptions) -> None:
        self.options = options
        mission = MissionMap.from_package(package, options.origin_lonlat)
        if mission.frame is None:
            raise PolicyError(
                "the package's nodes are in x, y metres: pass --origin LON,LAT, the same "
                "as the Atom's, to place them on Earth"
            )
        self.frame = mission.frame
        self.world = World.sample(mission, options.seed, hidden_rocks=options.hidden_rocks)
        self.world.obstacles.extend(options.obstacles)
        sx, sy = mission.nodes[mission.start]
        self.boat = Boat(sx, sy, heading=_first_heading(mission))
        self.rng = np.random.default_rng([options.seed, 5])
        host, _, port = options.gps_to.removeprefix("udp:").rpartition(":")
        if not options.gps_to.startswith("udp:") or not host or not port.isdigit():
            raise ValueError(f"--gps-to {options.gps_to}: write it as udp:HOST:PORT")
        self.gps_address = (host, int(port))
        self.gps_socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.session = zenoh.open(
            zenoh_config(
                list(options.listen),
                list(options.connect),
                options.mode,
                ZenohTls(options.tls_dir, "jetson") if options.tls_dir is not None else None,
            )
        )
        key = TOPICS["thrust"].expr(options.boat)
        self._thrust: tuple[float, ThrustCommand] | None = None
        self.thrust_sub = self.session.declare_subscriber(key, zenoh.handlers.RingChannel(16))
        self.publishers = (
            {
                n: self.session.declare_publisher(TOPICS[n].expr(options.boat))
                for n in ("waterline", "sonar", "depth")
            }
            if options.jetson
            else {}
        )
        self.camera, self.sweep, self.sonar = CameraModel(), SonarSweep(), SonarTracker()
        self.began = time.monotonic()
        self.steps = self.contacts = self.collisions = self.watchdog_stops = 0
        self.thrusts_heard = 0
        self.distance_m = 0.0
        self.track: list[tuple[float, float]] = [(self.boat.x, self.boat.y)]
        self._touching = self._watchdog_tripped = False
        self._stop = threading.Event()

    def _hear_thrust(self) -> None:
        """The motor driver: the latest command that came since the last step."""
        while (sample := self.thrust_sub.try_recv()) is not None:
            try:
                command = ThrustCommand.model_validate_json(sample.payload.to_bytes())
            except ValidationError:
                continue
            self._thrust = (time.monotonic(), command)
            self.thrusts_heard += 1

    def _now(self) -> float:
        return time.monotonic() - self.began

    def stop(self) -> None:
        self._stop.set()

    def step(self) -> None:
        b = self.boat
        self._hear_thrust()
        thrust = self._thrust
        fresh = thrust is not None and time.monotonic() - thrust[0] <= self.options.watchdog_s
        if thrust is not None and not fresh and not self._watchdog_tripped:
            self.watchdog_stops += 1
        self._watchdog_tripped = thrust is not None and not fresh
        speed, turn = (thrust[1].speed_mps, thrust[1].turn_rps) if fresh and thrust else (0, 0)
        here = (b.x, b.y)
        touching = not b.step(speed, turn, STEP_S, self.world)
        if touching:
            self.contacts += 1
            self.collisions += not self._touching
        self._touching = touching
        self.distance_m += math.dist(here, (b.x, b.y))
        if self.steps % 2 == 0:
            fix = self.world.gps((b.x, b.y), b.heading, b.speed, self.rng)
            epoch = nmea_epoch(fix, self.frame, dt.datetime.now(dt.UTC))
            self.gps_socket.sendto(("\r\n".join(epoch) + "\r\n").encode(), self.gps_address)
        if self.options.jetson:
            self._perceive()
        self.steps += 1
        if self.steps % 10 == 0:
            self.track.append((b.x, b.y))

    def _perceive(self) -> None:
        """What the Jetson would publish now: the camera at 5 Hz, two Ping360 beams, the
        echosounder at 2 Hz; all in the boat's frame (x ahead, y to port)."""
        b, now = self.boat, self._now()
        near = [o for o in self.world.obstacles if math.dist((b.x, b.y), (o.x, o.y)) < 40.0]
        c, s = math.cos(b.heading), math.sin(b.heading)

        def boat_frame(points: np.ndarray[Any, Any]) -> list[tuple[float, float]]:
            dx, dy = points[:, 0] - b.x, points[:, 1] - b.y
            ahead, port = dx * c + dy * s, -dx * s + dy * c
            return [(float(a), float(q)) for a, q in zip(ahead, port, strict=True)]

        if self.steps % 2 == 0:
            hits, misses = self.camera.scan(b.x, b.y, b.heading, near, self.rng)
            scan = WaterlineScan(
                time_s=now,
                frame_index=self.steps // 2,
                obstacle_points_m=boat_frame(hits),
                free_points_m=boat_frame(misses),
                # The ray camera has no pixels: the share of columns open to the range limit.
                water_fraction=len(misses) / max(1, len(hits) + len(misses)),
                segment_ms=0.0,  # no network ran
                track_ms=0.0,
            )
            self.publishers["waterline"].put(scan.model_dump_json().encode())
        sonar_seen = [o for o in near if o.kind in SONAR_KINDS]
        for _ in range(2):
            angle = self.sweep.next_angle()
            profile = ping360_scan(b.x, b.y, b.heading + angle, sonar_seen, self.rng)
            obstacle_range_m, clear_to_m = self.sonar.beam(profile, self.sweep.max_range_m, angle)
            beam = SonarReturn(
                time_s=now,
                angle_rad=angle,
                max_range_m=self.sweep.max_range_m,
                obstacle_range_m=obstacle_range_m,
                clear_to_m=clear_to_m,
            )
            self.publishers["sonar"].put(beam.model_dump_json().encode())
        if self.steps % 5 == 0:
            sounding = DepthSounding(time_s=now, depth_m=depth_under(b.x, b.y, near))
            self.publishers["depth"].put(sounding.model_dump_json().encode())

    def picture(self, out: str | Path) -> Path:
        """The track over the map and the obstacles (like `voyageur sim run`'s)."""
        from onboard.sim.figure import plot_mission
        from onboard.sim.run import SimOutcome

        outcome = SimOutcome(
            status="stopped",
            targets_visited=0,
            targets_reachable=0,
            edges={
                k: {"truth": "traversable" if v else "blocked", "found": None}
                for k, v in self.world.open_edges.items()
            },
            distance_m=self.distance_m,
            sim_time_s=self.steps * STEP_S,
            wall_time_s=self._now(),
            obstacle_contacts=self.contacts,
            collisions=self.collisions,
            trajectory=[*self.track, (self.boat.x, self.boat.y)],
        )
        title = (
            f"The hull under the Atom: {self.distance_m:.0f} m in {self.steps * STEP_S:.0f} s, "
            f"{self.collisions} collisions"
        )
        return plot_mission(self.world, outcome, out, title=title, obstacle_scale=1.0)

    def run(self, max_wall_s: float | None = None) -> dict[str, Any]:
        """Run until stopped (`stop()`, SIGTERM, Ctrl-C) or `max_wall_s`; what happened."""
        loop = RateLoop(1.0 / STEP_S)
        try:
            while not self._stop.is_set():
                loop.wait()
                if max_wall_s is not None and self._now() > max_wall_s:
                    break
                self.step()
        except KeyboardInterrupt:
            pass
        finally:
            self.close()
        mission = self.world.mission
        sx, sy = mission.nodes[mission.start]
        return {
            "steps": self.steps,
            "sim_time_s": round(self.steps * STEP_S, 1),
            "distance_m": round(self.distance_m, 1),
            "collisions": self.collisions,
            "obstacle_contacts": self.contacts,
            "watchdog_stops": self.watchdog_stops,
            "thrust_commands_heard": self.thrusts_heard,
            "final_xy_m": [round(self.boat.x, 2), round(self.boat.y, 2)],
            "from_start_m": round(math.dist((self.boat.x, self.boat.y), (sx, sy)), 2),
            "obstacles": len(self.world.obstacles),
            "max_lag_s": round(loop.max_lag_s, 4),
        }

    def close(self) -> None:
        self.thrust_sub.undeclare()  # type: ignore[no-untyped-call]
        for publisher in self.publishers.values():
            publisher.undeclare()  # type: ignore[no-untyped-call]
        self.session.close()  # type: ignore[no-untyped-call]
        self.gps_socket.close()


def _first_heading(mission: MissionMap) -> float:
    """Bow towards the nearest other node: how a crew puts the boat in the water."""
    sx, sy = mission.nodes[mission.start]
    others = [p for n, p in mission.nodes.items() if n != mission.start]
    if not others:
        return 0.0
    x, y = min(others, key=lambda p: math.dist(p, (sx, sy)))
    return math.atan2(y - sy, x - sx)
