"""The autopilot (ArduPilot Rover on a Pixhawk) over MAVLink 2, as the Atom talks to it.

The link sends the companion computer's heartbeat once a second and keeps the autopilot's
latest word: its mode and arming (HEARTBEAT), the EKF's position, course and speed
(GLOBAL_POSITION_INT, VFR_HUD, ATTITUDE), the GPS fix (GPS_RAW_INT) and the battery
(SYS_STATUS, BATTERY_STATUS). It drives the boat in GUIDED with body-frame velocity and yaw-rate
set-points (SET_POSITION_TARGET_LOCAL_NED) and stops it in HOLD. Modes and arming go as
COMMAND_LONGs whose COMMAND_ACKs are checked: a refusal is an `AutopilotError` naming the
autopilot's answer. A mode the link did not ask for (the pilot's switch on the RC transmitter)
is noticed and kept: the pilot always wins. With a signing key, every frame is signed and
unsigned or wrongly signed frames are dropped (MAVLink 2 signing).

Endpoints are pymavlink's: `udpin:0.0.0.0:14550`, `udpout:HOST:PORT`, `tcp:HOST:PORT`,
`/dev/ttyACM0` (with `baud`).
"""

from __future__ import annotations

import hashlib
import math
import os
import threading
import time
from dataclasses import dataclass, replace
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink picks its dialect: MAVLink 2

from pymavlink import mavutil

from shared.errors import VoyageurError

__all__ = [
    "ROVER_MODES",
    "AutopilotError",
    "AutopilotLink",
    "AutopilotState",
    "mav",
    "mavutil",
    "signing_key",
    "velocity_target",
]

mav = mavutil.mavlink

ROVER_MODES: dict[str, int] = {name: number for number, name in mavutil.mode_mapping_rover.items()}
"""ArduPilot Rover's flight modes by name (its `custom_mode` numbers)."""

# SET_POSITION_TARGET_LOCAL_NED: use the velocity and the yaw rate, ignore the rest.
VELOCITY_YAW_RATE_MASK = (
    mav.POSITION_TARGET_TYPEMASK_X_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_Z_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE
)

RESULTS = {
    mav.MAV_RESULT_ACCEPTED: "accepted",
    mav.MAV_RESULT_TEMPORARILY_REJECTED: "temporarily rejected",
    mav.MAV_RESULT_DENIED: "denied",
    mav.MAV_RESULT_UNSUPPORTED: "unsupported",
    mav.MAV_RESULT_FAILED: "failed",
    mav.MAV_RESULT_IN_PROGRESS: "in progress",
}


class AutopilotError(VoyageurError, RuntimeError):
    """The autopilot refused a command, or did not answer it."""


def signing_key(passphrase: str) -> bytes:
    """A MAVLink 2 signing key from a passphrase: SHA-256, as MAVProxy's `signing setup`."""
    return hashlib.sha256(passphrase.encode()).digest()


@dataclass(frozen=True)
class AutopilotState:
    """What the autopilot last said; `None` where it has not said it yet."""

    heartbeat_s: float | None = None  # monotonic time of its last heartbeat
    mode: str | None = None
    armed: bool = False
    lon: float | None = None
    lat: float | None = None
    heading_deg: float | None = None  # course over ground, clockwise from north
    speed_mps: float | None = None
    yaw_rate_rps: float | None = None  # positive turning clockwise (to starboard)
    fix_type: int = 0  # GPS_FIX_TYPE: 3 is a 3D fix
    hdop: float | None = None
    satellites: int | None = None
    battery_v: float | None = None
    battery_percent: int | None = None
    pilot_mode: str | None = None  # a mode the pilot chose, not the link; cleared on request
    positions: int = 0  # GLOBAL_POSITION_INTs heard: a new one is a new fix
    fence_breached: bool = False  # FENCE_STATUS: the boat is outside its fence
    prearm_ok: bool | None = None  # SYS_STATUS' pre-arm check bit, where the autopilot sets it
    messages: tuple[str, ...] = ()  # its last STATUSTEXTs ("PreArm: GPS 1: Bad fix")

    def heartbeat_age_s(self, now: float | None = None) -> float:
        if self.heartbeat_s is None:
            return math.inf
        return (time.monotonic() if now is None else now) - self.heartbeat_s


def velocity_target(
    speed_mps: float, yaw_rate_rps: float, boot_ms: int, system: int, component: int
) -> Any:
    """A body-frame GUIDED set-point: `speed_mps` ahead, turning at `yaw_rate_rps` (positive
    to starboard, as NED's yaw)."""
    return mav.MAVLink_set_position_target_local_ned_message(
        boot_ms,
        system,
        component,
        mav.MAV_FRAME_BODY_NED,
        VELOCITY_YAW_RATE_MASK,
        0.0,
        0.0,
        0.0,
        float(speed_mps),
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        float(yaw_rate_rps),
    )


class AutopilotLink:
    """A MAVLink 2 link to the autopilot: a reader thread, a heartbeat, commands with ACKs."""

    def __init__(
        self,
        endpoint: str,
        *,
        baud: int = 57600,
        system_id: int = 1,
        component_id: int = mav.MAV_COMP_ID_ONBOARD_COMPUTER,
        target_system: int = 1,
        target_component: int = 1,
        key: bytes | None = None,
    ) -> None:
        self.endpoint = endpoint
        self.target = (target_system, target_component)
        try:
            self.connection = mavutil.mavlink_connection(
                endpoint, baud=baud, source_system=system_id, source_component=component_id
            )
        except (OSError, ValueError) as exc:
            raise AutopilotError(f"cannot open the autopilot link {endpoint} ({exc})") from None
        if key is not None:
            self.connection.setup_signing(key, sign_outgoing=True)
        self._state = AutopilotState()
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._acks: dict[int, int] = {}
        self._mission: list[Any] = []  # the mission protocol's requests and acks, in order
        self._params: dict[str, float] = {}  # PARAM_VALUEs heard, by name
        self._ack = threading.Condition(self._lock)
        self._wanted_mode: str | None = None
        self._stop = threading.Event()
        self._began = time.monotonic()
        self._threads = [
            threading.Thread(target=self._read, name="mavlink-read", daemon=True),
            threading.Thread(target=self._beat, name="mavlink-heartbeat", daemon=True),
        ]
        for thread in self._threads:
            thread.start()

    # -- what the autopilot says ------------------------------------------------------------

    def state(self) -> AutopilotState:
        with self._lock:
            return self._state

    def wait_heartbeat(self, timeout_s: float = 10.0) -> AutopilotState:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            state = self.state()
            if state.heartbeat_s is not None:
                return state
            time.sleep(0.05)
        raise AutopilotError(
            f"no heartbeat from the autopilot on {self.endpoint} in {timeout_s:g} s: check "
            "the cable or address, and that the autopilot sends MAVLink on that port"
        )

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                message = self.connection.recv_match(blocking=True, timeout=0.2)
            except (OSError, ValueError):  # a closed socket, or a frame it cannot parse
                if self._stop.is_set():
                    return
                continue
            if message is None or message.get_type() == "BAD_DATA":
                continue
            if message.get_srcSystem() != self.target[0]:
                continue  # another vehicle, or a ground station on the same link
            self._take(message)

    def _take(self, m: Any) -> None:
        kind = m.get_type()
        with self._lock:
            s = self._state
            if kind == "HEARTBEAT" and m.get_srcComponent() == self.target[1]:
                mode = mavutil.mode_mapping_rover.get(m.custom_mode, f"mode {m.custom_mode}")
                pilot = s.pilot_mode
                wanted = self._wanted_mode
                if wanted is not None and mode != wanted and s.mode == wanted:
                    pilot = mode  # it was ours, and changed without us
                s = replace(
                    s,
                    heartbeat_s=time.monotonic(),
                    mode=mode,
                    armed=bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED),
                    pilot_mode=pilot,
                )
            elif kind == "GLOBAL_POSITION_INT":
                s = replace(
                    s,
                    lat=m.lat / 1e7,
                    lon=m.lon / 1e7,
                    heading_deg=m.hdg / 100.0 if m.hdg != 65535 else s.heading_deg,
                    speed_mps=math.hypot(m.vx, m.vy) / 100.0,
                    positions=s.positions + 1,
                )
            elif kind == "VFR_HUD":
                s = replace(s, speed_mps=float(m.groundspeed), heading_deg=float(m.heading))
            elif kind == "ATTITUDE":
                s = replace(s, yaw_rate_rps=float(m.yawspeed))
            elif kind == "GPS_RAW_INT":
                s = replace(
                    s,
                    fix_type=int(m.fix_type),
                    hdop=m.eph / 100.0 if m.eph != 65535 else None,
                    satellites=m.satellites_visible if m.satellites_visible != 255 else None,
                )
            elif kind == "STATUSTEXT":
                text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
                s = replace(s, messages=(*s.messages[-9:], text.rstrip("\x00")))
            elif kind == "SYS_STATUS":
                prearm = mav.MAV_SYS_STATUS_PREARM_CHECK
                s = replace(
                    s,
                    prearm_ok=(
                        bool(m.onboard_control_sensors_health & prearm)
                        if m.onboard_control_sensors_present & prearm
                        else s.prearm_ok
                    ),
                    battery_v=m.voltage_battery / 1000.0 if m.voltage_battery != 65535 else None,
                    battery_percent=m.battery_remaining if m.battery_remaining >= 0 else None,
                )
            elif kind == "BATTERY_STATUS" and m.battery_remaining >= 0:
                s = replace(s, battery_percent=int(m.battery_remaining))
            elif kind == "COMMAND_ACK":
                self._acks[int(m.command)] = int(m.result)
                self._ack.notify_all()
            elif kind == "FENCE_STATUS":
                s = replace(s, fence_breached=bool(m.breach_status))
            elif kind == "PARAM_VALUE":
                name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
                self._params[name.rstrip("\x00")] = float(m.param_value)
                self._ack.notify_all()
            elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"):
                self._mission.append(m)
                self._ack.notify_all()
            self._state = s

    # -- what the link says -----------------------------------------------------------------

    def _send(self, message: Any) -> None:
        with self._send_lock:
            self.connection.mav.send(message)

    def _beat(self) -> None:
        while not self._stop.is_set():
            self._send(
                mav.MAVLink_heartbeat_message(
                    mav.MAV_TYPE_ONBOARD_CONTROLLER,
                    mav.MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    mav.MAV_STATE_ACTIVE,
                    3,
                )
            )
            self._stop.wait(1.0)

    def command(self, command: int, *params: float, timeout_s: float = 3.0) -> None:
        """A COMMAND_LONG, sent until its COMMAND_ACK comes (MAVLink's own retry): raises
        `AutopilotError` on a refusal or no answer."""
        values = [float(p) for p in params] + [0.0] * (7 - len(params))
        deadline = time.monotonic() + timeout_s
        with self._lock:
            self._acks.pop(command, None)
        for confirmation in range(5):
            self._send(
                mav.MAVLink_command_long_message(*self.target, command, confirmation, *values)
            )
            with self._ack:
                self._ack.wait_for(
                    lambda: command in self._acks,
                    timeout=max(0.0, min(0.6, deadline - time.monotonic())),
                )
                result = self._acks.get(command)
            if result is not None and result != mav.MAV_RESULT_IN_PROGRESS:
                break
            if time.monotonic() >= deadline:
                break
        name = mav.enums["MAV_CMD"][command].name if command in mav.enums["MAV_CMD"] else command
        if result is None or result == mav.MAV_RESULT_IN_PROGRESS:
            raise AutopilotError(f"the autopilot did not answer {name} in {timeout_s:g} s")
        if result != mav.MAV_RESULT_ACCEPTED:
            raise AutopilotError(f"the autopilot refused {name}: {RESULTS.get(result, result)}")

    def set_mode(self, name: str, timeout_s: float = 3.0) -> None:
        """Ask for a mode by name (GUIDED, HOLD, MANUAL, RTL...) and wait until the heartbeat
        shows it. Asking clears a pilot's mode: the pilot handed the boat back."""
        if name not in ROVER_MODES:
            raise ValueError(f"no Rover mode {name!r}; the modes are {', '.join(ROVER_MODES)}")
        with self._lock:
            self._wanted_mode = name
            self._state = replace(self._state, pilot_mode=None)
        self.command(
            mav.MAV_CMD_DO_SET_MODE,
            mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            ROVER_MODES[name],
            timeout_s=timeout_s,
        )
        deadline = time.monotonic() + timeout_s
        while self.state().mode != name:
            if time.monotonic() > deadline:
                raise AutopilotError(
                    f"the autopilot accepted {name} but still reports {self.state().mode}"
                )
            time.sleep(0.05)

    def arm(self, timeout_s: float = 3.0) -> None:
        self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=timeout_s)

    def disarm(self, timeout_s: float = 3.0) -> None:
        self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, timeout_s=timeout_s)

    def estop(self, timeout_s: float = 2.0) -> None:
        """Disarm now, in any mode and moving (ArduPilot's forced disarm, 21196)."""
        self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196, timeout_s=timeout_s)

    def drive(self, speed_mps: float, turn_rps: float) -> bool:
        """One GUIDED set-point from the MPC: `speed_mps` ahead, `turn_rps` counter-clockwise
        (the local stack's convention; NED's yaw rate is its negative). Sent only while the
        autopilot is in GUIDED and no pilot has taken over; False when not sent."""
        state = self.state()
        if state.mode != "GUIDED" or state.pilot_mode is not None:
            return False
        boot_ms = int((time.monotonic() - self._began) * 1000) & 0xFFFFFFFF
        self._send(velocity_target(speed_mps, -turn_rps, boot_ms, *self.target))
        return True

    def upload_fence(self, vertices: list[tuple[float, float]], timeout_s: float = 10.0) -> None:
        """An inclusion fence (lon, lat vertices) through MAVLink's mission protocol: the
        count, then each vertex the autopilot asks for, then its MISSION_ACK."""
        fence = mav.MAV_MISSION_TYPE_FENCE
        with self._lock:
            self._mission.clear()
        self._send(mav.MAVLink_mission_count_message(*self.target, len(vertices), fence))
        deadline = time.monotonic() + timeout_s
        while True:
            with self._ack:
                self._ack.wait_for(
                    lambda: bool(self._mission), timeout=max(0.0, deadline - time.monotonic())
                )
                message = self._mission.pop(0) if self._mission else None
            if message is None:
                raise AutopilotError(f"the autopilot did not take the fence in {timeout_s:g} s")
            if message.get_type() == "MISSION_ACK":
                if message.type != mav.MAV_MISSION_ACCEPTED:
                    why = mav.enums["MAV_MISSION_RESULT"][message.type].name
                    raise AutopilotError(f"the autopilot refused the fence: {why}")
                return
            seq = int(message.seq)
            if not 0 <= seq < len(vertices):
                continue
            lon, lat = vertices[seq]
            self._send(
                mav.MAVLink_mission_item_int_message(
                    *self.target,
                    seq,
                    mav.MAV_FRAME_GLOBAL,
                    mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                    0,
                    0,
                    float(len(vertices)),
                    0.0,
                    0.0,
                    0.0,
                    round(lat * 1e7),
                    round(lon * 1e7),
                    0.0,
                    fence,
                )
            )

    def param(self, name: str, timeout_s: float = 3.0) -> float:
        """A parameter's value, read from the autopilot (PARAM_REQUEST_READ, then its
        PARAM_VALUE); `AutopilotError` when it does not answer (no such parameter)."""
        with self._lock:
            self._params.pop(name, None)
        return self._await_param(
            name, mav.MAVLink_param_request_read_message(*self.target, name.encode(), -1), timeout_s
        )

    def set_param(self, name: str, value: float, timeout_s: float = 3.0) -> float:
        """Set a parameter and read back what the autopilot holds now (its PARAM_VALUE echo):
        `AutopilotError` when it does not answer or holds another value."""
        with self._lock:
            self._params.pop(name, None)
        message = mav.MAVLink_param_set_message(
            *self.target, name.encode(), float(value), mav.MAV_PARAM_TYPE_REAL32
        )
        held = self._await_param(name, message, timeout_s)
        if not math.isclose(held, value, abs_tol=1e-6):
            raise AutopilotError(f"the autopilot holds {name} = {held:g}, not the {value:g} asked")
        return held

    def _await_param(self, name: str, message: Any, timeout_s: float) -> float:
        deadline = time.monotonic() + timeout_s
        while True:
            self._send(message)  # again each 0.5 s: a lost frame is MAVLink's to resend
            with self._ack:
                self._ack.wait_for(
                    lambda: name in self._params,
                    timeout=max(0.0, min(0.5, deadline - time.monotonic())),
                )
                found = self._params.get(name)
            if found is not None:
                return found
            if time.monotonic() >= deadline:
                raise AutopilotError(
                    f"the autopilot did not answer for parameter {name} in {timeout_s:g} s "
                    "(no such parameter on this firmware?)"
                )

    def loiter(self) -> None:
        """Hold position (LOITER), unless a pilot has the boat. Not HOLD: on a boat HOLD
        cuts the throttle and it drifts."""
        if self.state().pilot_mode is None:
            self.set_mode("LOITER")

    def hold(self) -> None:
        """Stop the boat where it is (HOLD), unless a pilot has it."""
        if self.state().pilot_mode is None:
            self.set_mode("HOLD")

    def close(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self.connection.close()
