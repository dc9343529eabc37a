"""ArduPilot Rover as its companion computer sees it, on real MAVLink 2 over UDP, for tests and
the bench (ArduPilot's own SITL does not install here).

It listens on a UDP port (`udpin`) and answers whoever sends to it: heartbeats at 1 Hz with
its mode and arming, GLOBAL_POSITION_INT, GPS_RAW_INT, VFR_HUD and ATTITUDE at 5 Hz,
SYS_STATUS and BATTERY_STATUS at 1 Hz. It takes COMMAND_LONG DO_SET_MODE and
COMPONENT_ARM_DISARM with a COMMAND_ACK each (arming is denied without a 3D fix, as the
pre-arm checks do), and in GUIDED obeys body-frame velocity and yaw-rate set-points, stopping
when none came for 3 s (GUIDED's timeout). HOLD stops the boat; MANUAL leaves it to the
pilot's sticks (none here: it drifts to a stop). The hull is the simulator's `Boat` on open
water. It takes an inclusion fence by the mission protocol (MISSION_COUNT, MISSION_REQUEST_INT
per vertex, MISSION_ACK), reports FENCE_STATUS, and on a breach does Rover's fence action:
HOLD. Faults for tests: the pilot's mode switch, a silent autopilot, a battery, no fix.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any

from shapely.geometry import Point as ShapelyPoint
from shapely.geometry import Polygon

from onboard.hardware.mavlink import ROVER_MODES, mav, mavutil
from onboard.sim.world import Boat
from shared.geo import LocalFrame

__all__ = ["OpenWater", "SimulatedAutopilot"]

GUIDED_TIMEOUT_S = 3.0
STEP_S = 0.05


@dataclass(frozen=True)
class OpenWater:
    """Water with nothing in it and no current: all the autopilot's hull needs."""

    drift_mps: tuple[float, float] = (0.0, 0.0)

    def blocked(self, p: tuple[float, float], heading: float = 0.0, hull: Any = None) -> bool:
        return False


class SimulatedAutopilot:
    def __init__(
        self,
        port: int,
        home_lonlat: tuple[float, float],
        *,
        heading_deg: float = 0.0,
        key: bytes | None = None,
        battery_wh: float = 100.0,
        system_id: int = 1,
    ) -> None:
        self.frame = LocalFrame(*home_lonlat)
        # The simulator's heading is counter-clockwise from east; a compass's clockwise from north.
        self.boat = Boat(0.0, 0.0, heading=math.radians(90.0 - heading_deg))
        self.water = OpenWater()
        self.connection = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=system_id, source_component=1
        )
        if key is not None:
            self.connection.setup_signing(key, sign_outgoing=True)
        self.mode = "HOLD"
        self.armed = False
        self.fix_type = 3
        self.battery_wh = self.capacity_wh = battery_wh
        self.silent_until = 0.0
        self.setpoint: tuple[float, float, float] | None = None  # (time, speed, NED yaw rate)
        self.setpoints_heard = 0
        self.yaw_rate_ned = 0.0
        self.fence: Polygon | None = None  # lon, lat; uploaded by the mission protocol
        self._fence_items: list[Any] = []
        self.breached = False
        self.breaches = 0
        self.refused_frames = 0
        self.commands: list[tuple[str, str]] = []  # (command, result), for the tests to read
        self._began = time.monotonic()
        self._peer = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sim-autopilot", daemon=True)
        self._thread.start()

    # -- faults -----------------------------------------------------------------------------

    def pilot_switch(self, mode: str) -> None:
        """The pilot's mode switch on the transmitter: the autopilot changes mode at once."""
        self.mode = mode

    def go_silent(self, seconds: float) -> None:
        """No frame at all for a while: a loose cable, a rebooting autopilot."""
        self.silent_until = time.monotonic() + seconds

    def set_battery(self, percent: float) -> None:
        self.battery_wh = self.capacity_wh * percent / 100.0

    @property
    def lonlat(self) -> tuple[float, float]:
        return self.frame.to_lonlat(self.boat.x, self.boat.y)

    @property
    def heading_deg(self) -> float:
        return (90.0 - math.degrees(self.boat.heading)) % 360.0

    # -- the loop ---------------------------------------------------------------------------

    def _run(self) -> None:
        step = 0
        next_at = time.monotonic()
        while not self._stop.is_set():
            self._receive()
            self._move()
            self._check_fence()
            if time.monotonic() >= self.silent_until and self._peer:
                self._report(step)
            step += 1
            next_at += STEP_S
            self._stop.wait(max(0.0, next_at - time.monotonic()))

    def _receive(self) -> None:
        while True:
            try:
                m = self.connection.recv_match(blocking=False)
            except (OSError, ValueError):
                return
            if m is None:
                return
            if m.get_type() == "BAD_DATA":
                self.refused_frames += 1
                continue
            self._peer = True
            if time.monotonic() < self.silent_until:
                continue  # a rebooting autopilot hears nothing either
            kind = m.get_type()
            if kind == "COMMAND_LONG":
                self._command(m)
            elif kind == "MISSION_COUNT" and m.mission_type == mav.MAV_MISSION_TYPE_FENCE:
                self._fence_items = [None] * int(m.count)
                self._request_fence_item(0)
            elif kind == "MISSION_ITEM_INT" and m.mission_type == mav.MAV_MISSION_TYPE_FENCE:
                self._take_fence_item(m)
            elif kind == "SET_POSITION_TARGET_LOCAL_NED" and self.mode == "GUIDED":
                self.setpoint = (time.monotonic(), float(m.vx), float(m.yaw_rate))
                self.setpoints_heard += 1

    def _request_fence_item(self, seq: int) -> None:
        fence = mav.MAV_MISSION_TYPE_FENCE
        if seq < len(self._fence_items):
            self.connection.mav.mission_request_int_send(0, 0, seq, fence)
            return
        self.fence = Polygon([(lon, lat) for lon, lat in self._fence_items if lon is not None])
        self.connection.mav.mission_ack_send(0, 0, mav.MAV_MISSION_ACCEPTED, fence)

    def _take_fence_item(self, m: Any) -> None:
        seq = int(m.seq)
        if not 0 <= seq < len(self._fence_items):
            return
        if m.command != mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION:
            self.connection.mav.mission_ack_send(
                0, 0, mav.MAV_MISSION_UNSUPPORTED, mav.MAV_MISSION_TYPE_FENCE
            )
            return
        self._fence_items[seq] = (m.y / 1e7, m.x / 1e7)
        self._request_fence_item(seq + 1)

    def _check_fence(self) -> None:
        """Outside the fence, Rover's fence action (FENCE_ACTION = Hold) stops the boat."""
        if self.fence is None:
            return
        outside = not self.fence.contains(ShapelyPoint(*self.lonlat))
        if outside and not self.breached:
            self.breaches += 1
            self.mode, self.setpoint = "HOLD", None
        self.breached = outside

    def _command(self, m: Any) -> None:
        result = mav.MAV_RESULT_UNSUPPORTED
        if m.command == mav.MAV_CMD_DO_SET_MODE:
            names = {v: k for k, v in ROVER_MODES.items()}
            if int(m.param2) in names:
                self.mode = names[int(m.param2)]
                self.setpoint = None
                result = mav.MAV_RESULT_ACCEPTED
            else:
                result = mav.MAV_RESULT_DENIED
        elif m.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if m.param1 == 1 and self.fix_type < 3:
                result = mav.MAV_RESULT_DENIED  # pre-arm: no 3D fix
            else:
                self.armed = m.param1 == 1
                result = mav.MAV_RESULT_ACCEPTED
        name = mav.enums["MAV_CMD"][m.command].name if m.command in mav.enums["MAV_CMD"] else ""
        self.commands.append((name, mav.enums["MAV_RESULT"][result].name))
        self.connection.mav.command_ack_send(m.command, result)

    def _move(self) -> None:
        speed, turn = 0.0, 0.0
        now = time.monotonic()
        if self.armed and self.mode == "GUIDED" and self.setpoint is not None:
            at, speed_cmd, yaw_rate = self.setpoint
            if now - at <= GUIDED_TIMEOUT_S:
                speed, turn = speed_cmd, -yaw_rate  # NED's yaw rate is clockwise
        before = self.boat.heading
        self.boat.step(speed, turn, STEP_S, self.water)
        turned = math.remainder(self.boat.heading - before, math.tau)
        self.yaw_rate_ned = -turned / STEP_S
        # A small survey boat's draw: 20 W idle electronics, up to 200 W at full speed.
        watts = 20.0 + 180.0 * (abs(self.boat.speed) / self.boat.top_speed_mps) ** 2
        self.battery_wh = max(0.0, self.battery_wh - watts * STEP_S / 3600.0)

    def _report(self, step: int) -> None:
        send = self.connection.mav
        boot_ms = int((time.monotonic() - self._began) * 1000) & 0xFFFFFFFF
        if step % 20 == 0:
            base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
            state = mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY
            send.heartbeat_send(
                mav.MAV_TYPE_SURFACE_BOAT,
                mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                base,
                ROVER_MODES.get(self.mode, 0),
                state,
            )
            percent = round(100.0 * self.battery_wh / self.capacity_wh)
            volts = 12.0 + 4.8 * self.battery_wh / self.capacity_wh  # a 4S pack, 12.0-16.8 V
            prearm = mav.MAV_SYS_STATUS_PREARM_CHECK
            healthy = prearm if self.fix_type >= 3 else 0
            send.sys_status_send(
                prearm, prearm, healthy, 300, int(volts * 1000), -1, percent, 0, 0, 0, 0, 0, 0
            )
            if not healthy:
                send.statustext_send(mav.MAV_SEVERITY_CRITICAL, b"PreArm: GPS 1: Bad fix")
            if self.fence is not None:
                send.fence_status_send(
                    int(self.breached), self.breaches, 1 if self.breached else 0, boot_ms
                )
            send.battery_status_send(0, 0, 0, 32767, [65535] * 10, -1, -1, -1, percent)
        if step % 4 == 0:
            lon, lat = self.lonlat
            b = self.boat
            north = b.speed * math.sin(b.heading)
            east = b.speed * math.cos(b.heading)
            send.global_position_int_send(
                boot_ms,
                round(lat * 1e7),
                round(lon * 1e7),
                0,
                0,
                round(north * 100),
                round(east * 100),
                0,
                round(self.heading_deg * 100) % 36000,
            )
            send.gps_raw_int_send(
                boot_ms * 1000,
                self.fix_type,
                round(lat * 1e7),
                round(lon * 1e7),
                0,
                90 if self.fix_type >= 3 else 65535,
                65535,
                round(abs(b.speed) * 100),
                round(self.heading_deg * 100) % 36000,
                12 if self.fix_type >= 3 else 0,
            )
            send.vfr_hud_send(abs(b.speed), abs(b.speed), round(self.heading_deg), 0, 0.0, 0.0)
            yaw = math.remainder(math.radians(self.heading_deg), math.tau)  # NED, -pi..pi
            send.attitude_send(boot_ms, 0.0, 0.0, yaw, 0.0, 0.0, self.yaw_rate_ned)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.connection.close()
