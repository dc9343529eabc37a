"""ArduPilot Rover as its companion computer sees it, on real MAVLink 2 over UDP, for tests and
the bench (ArduPilot's own SITL does not install here).

It listens on a UDP port (`udpin`) and answers whoever sends to it: heartbeats at 1 Hz with
its mode and arming, GLOBAL_POSITION_INT, GPS_RAW_INT, VFR_HUD and ATTITUDE at 5 Hz,
SYS_STATUS and BATTERY_STATUS at 1 Hz. It takes COMMAND_LONG DO_SET_MODE and
COMPONENT_ARM_DISARM with a COMMAND_ACK each (arming fails without a 3D fix, with the
pre-arm check's STATUSTEXT, as ArduPilot's arming checks do), and in GUIDED obeys body-frame
velocity and yaw-rate set-points, stopping when none came for 3 s (GUIDED's timeout).

Modes as Rover runs them on a boat: HOLD cuts the throttle (the boat drifts with the
current); LOITER holds its position within `LOIT_RADIUS`; RTL sails home at `RTL_SPEED` (or
`CRUISE_SPEED`) and holds there; MANUAL leaves it to the pilot's sticks (none here: it drifts).
The hull is the simulator's `Boat` on open water with an optional current.

Parameters by the parameter protocol (PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET, each
answered with PARAM_VALUE; a name it does not have is not answered), with Rover's defaults
where the Atom's safety lies (`Rover/Parameters.cpp`, `libraries/AC_Fence`): the fence off
(`FENCE_ENABLE` 0), its action RTL (`FENCE_ACTION` 1), `FS_ACTION` Hold after `FS_TIMEOUT`
1.5 s, the GCS failsafe off. An inclusion fence comes by the mission protocol (MISSION_COUNT,
MISSION_REQUEST_INT per vertex, MISSION_ACK). With the fence enabled and the boat armed, a
breach is reported (FENCE_STATUS, a "Fence Breached" STATUSTEXT) and `FENCE_ACTION` is done
as Rover does it (`Rover/fence.cpp`): 0 report only, 1 RTL, 2 Hold, 3 and 4 SmartRTL, here
RTL (no breadcrumbs kept). Disabled, the fence is not checked at all.

Faults for tests: the pilot's mode switch and RC disarm, a ground station's disarm, a silent
autopilot, a battery, no fix, a current.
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

# Rover's defaults for what the companion computer reads and sets (value, MAV_PARAM_TYPE).
_INT8, _REAL32 = mav.MAV_PARAM_TYPE_INT8, mav.MAV_PARAM_TYPE_REAL32
ROVER_DEFAULTS: dict[str, tuple[float, int]] = {
    "FRAME_CLASS": (2, _INT8),  # a boat
    "FENCE_ENABLE": (0, _INT8),
    "FENCE_TYPE": (6, _INT8),  # circle and polygon
    "FENCE_ACTION": (1, _INT8),  # RTL
    "FENCE_MARGIN": (2.0, _REAL32),
    "FS_ACTION": (2, _INT8),  # Hold
    "FS_TIMEOUT": (1.5, _REAL32),
    "FS_THR_ENABLE": (1, _INT8),
    "FS_GCS_ENABLE": (0, _INT8),
    "BATT_FS_LOW_ACT": (0, _INT8),
    "BATT_FS_CRT_ACT": (0, _INT8),
    "CRUISE_SPEED": (2.0, _REAL32),
    "RTL_SPEED": (0.0, _REAL32),
    "LOIT_RADIUS": (2.0, _REAL32),
    "SYSID_MYGCS": (255, _INT8),
}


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
        self.params = {name: value for name, (value, _) in ROVER_DEFAULTS.items()}
        self.anchor: tuple[float, float] | None = None  # LOITER's point, local metres
        self.texts: list[str] = []  # STATUSTEXTs sent, for the tests to read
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
        self._set_mode(mode)

    def rc_disarm(self) -> None:
        """The pilot's disarm (the arming switch, or the throttle stick held left)."""
        self.armed, self.setpoint = False, None

    def gcs_disarm(self) -> None:
        """A ground station's disarm (QGroundControl's slider, MAVProxy's `disarm`)."""
        self.armed, self.setpoint = False, None
        self.commands.append(("MAV_CMD_COMPONENT_ARM_DISARM", "MAV_RESULT_ACCEPTED (GCS)"))

    def set_current(self, east_mps: float, north_mps: float) -> None:
        """Water moving under the boat: in HOLD it drifts, in LOITER it holds."""
        self.water = OpenWater((east_mps, north_mps))

    def go_silent(self, seconds: float) -> None:
        """No frame at all for a while: a loose cable, a rebooting autopilot."""
        self.silent_until = time.monotonic() + seconds

    @property
    def silent(self) -> bool:
        """Inside a `go_silent` spell."""
        return time.monotonic() < self.silent_until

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
            elif kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
                self._parameter(m)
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

    def _parameter(self, m: Any) -> None:
        names = list(self.params)
        kind = m.get_type()
        if kind == "PARAM_REQUEST_LIST":
            wanted = names
        else:
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
            name = name.rstrip("\x00")
            if kind == "PARAM_REQUEST_READ" and m.param_index >= 0:
                name = names[m.param_index] if m.param_index < len(names) else ""
            if name not in self.params:
                return  # ArduPilot says nothing of a parameter it does not have
            if kind == "PARAM_SET":
                self.params[name] = float(m.param_value)
            wanted = [name]
        for name in wanted:
            self.connection.mav.param_value_send(
                name.encode(),
                self.params[name],
                ROVER_DEFAULTS[name][1],
                len(names),
                names.index(name),
            )

    def _say(self, severity: int, text: str) -> None:
        self.texts.append(text)
        self.connection.mav.statustext_send(severity, text.encode()[:50])

    def _set_mode(self, mode: str) -> None:
        self.mode, self.setpoint = mode, None
        self.anchor = (self.boat.x, self.boat.y) if mode == "LOITER" else None

    def _check_fence(self) -> None:
        """Rover's fence: checked only while enabled; on a new breach while armed, its
        FENCE_ACTION (1 RTL, 2 Hold, 3-4 SmartRTL: RTL here; 0 reports only)."""
        if self.fence is None or not self.params["FENCE_ENABLE"]:
            self.breached = False
            return
        outside = not self.fence.contains(ShapelyPoint(*self.lonlat))
        if outside and not self.breached:
            self.breaches += 1
            if self.armed:
                self._say(mav.MAV_SEVERITY_NOTICE, "Fence Breached")
                action = int(self.params["FENCE_ACTION"])
                if action in (1, 3, 4):
                    self._set_mode("RTL")
                elif action == 2:
                    self._set_mode("HOLD")
        self.breached = outside

    def _command(self, m: Any) -> None:
        result = mav.MAV_RESULT_UNSUPPORTED
        if m.command == mav.MAV_CMD_DO_SET_MODE:
            names = {v: k for k, v in ROVER_MODES.items()}
            if int(m.param2) in names:
                self._set_mode(names[int(m.param2)])
                result = mav.MAV_RESULT_ACCEPTED
            else:
                result = mav.MAV_RESULT_DENIED
        elif m.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if m.param1 == 1 and self.fix_type < 3:
                self._say(mav.MAV_SEVERITY_CRITICAL, "PreArm: GPS 1: Bad fix")
                result = mav.MAV_RESULT_FAILED  # the arming checks failed, as ArduPilot says
            else:
                self.armed = m.param1 == 1
                result = mav.MAV_RESULT_ACCEPTED
        name = mav.enums["MAV_CMD"][m.command].name if m.command in mav.enums["MAV_CMD"] else ""
        self.commands.append((name, mav.enums["MAV_RESULT"][result].name))
        self.connection.mav.command_ack_send(m.command, result)

    def _toward(self, x: float, y: float, speed: float) -> tuple[float, float]:
        """Speed and turn rate that steer the boat to (x, y): a proportional heading hold,
        slowing within a few metres."""
        b = self.boat
        distance = math.hypot(x - b.x, y - b.y)
        if distance < 0.5:
            return 0.0, 0.0
        error = math.remainder(math.atan2(y - b.y, x - b.x) - b.heading, math.tau)
        ahead = speed * max(0.0, math.cos(error)) * min(1.0, distance / 5.0)
        return ahead, max(-1.0, min(1.0, 1.5 * error))

    def _move(self) -> None:
        speed, turn = 0.0, 0.0
        now = time.monotonic()
        if self.armed and self.mode == "GUIDED" and self.setpoint is not None:
            at, speed_cmd, yaw_rate = self.setpoint
            if now - at <= GUIDED_TIMEOUT_S:
                speed, turn = speed_cmd, -yaw_rate  # NED's yaw rate is clockwise
        elif self.armed and self.mode == "RTL":
            cruise = self.params["RTL_SPEED"] or self.params["CRUISE_SPEED"]
            speed, turn = self._toward(0.0, 0.0, cruise)  # home is where it booted
        elif self.armed and self.mode == "LOITER" and self.anchor is not None:
            off = math.hypot(self.anchor[0] - self.boat.x, self.anchor[1] - self.boat.y)
            if off > self.params["LOIT_RADIUS"]:
                speed, turn = self._toward(*self.anchor, 1.0)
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
