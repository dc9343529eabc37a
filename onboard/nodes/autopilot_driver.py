"""The Atom's side of ArduPilot Rover: it drives the boat in GUIDED, and the autopilot and the
people around the boat stay in charge.

Who wins, first first:

1. **ArduPilot's failsafes.** The Atom turns the fence on (`FENCE_ENABLE`, the polygon bit of
   `FENCE_TYPE`, `FENCE_ACTION` RTL: each set and read back) before it arms. A breach the
   autopilot reports (FENCE_STATUS) is its fence action's to handle: the mission pauses and
   the Atom sends no mode, no set-point.
2. **A human.** A disarm the Atom did not send (an RC switch, a ground station) or a mode it
   did not ask for (the pilot's switch): the mission pauses, the reason is recorded (the
   autopilot's last STATUSTEXT), and nothing is re-armed or re-engaged until an operator
   resumes. An operator's emergency stop is a disarm of the Atom's own, re-armed the same
   way.
3. **The link.** A silence shorter than `timeout_s` rides through. A longer one pauses the
   mission (where `FS_GCS_ENABLE` is set, the autopilot's own GCS failsafe acts too). When
   heartbeats return with the boat still armed in GUIDED, the mission resumes by itself and
   says so; in any other mode the autopilot or a human acted, and 1 or 2 holds.
4. **The Atom's own fence check**: its pose outside the mission's fence where the autopilot
   says inside (a fence the autopilot does not hold): LOITER, paused.

Where the Atom holds the boat it asks for LOITER, which holds position: HOLD on a boat cuts
the throttle and it drifts. An arming refusal is logged with the autopilot's reason, and
retried at most every `retry_s`.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable

from shapely.geometry import Polygon

from onboard.executor.core import Executor
from onboard.hardware.mavlink import AutopilotError, AutopilotLink, AutopilotState
from shared.geo import LocalFrame
from shared.messages import EventKind

__all__ = ["FENCE_PARAMETERS", "AutopilotDriver"]

log = logging.getLogger(__name__)

FENCE_POLYGON = 4  # FENCE_TYPE's polygon bit
FENCE_RTL = 1  # FENCE_ACTION on Rover: RTL (Hold where RTL cannot run)
FENCE_PARAMETERS = {"FENCE_ENABLE": 1.0, "FENCE_ACTION": float(FENCE_RTL)}

Record = Callable[[EventKind, float, str], None]


class AutopilotDriver:
    """What the Atom asks of the autopilot each control step, and what it leaves to it."""

    def __init__(
        self,
        link: AutopilotLink,
        executor: Executor,
        fence: Polygon,
        frame: LocalFrame,
        record: Record,
        *,
        timeout_s: float = 3.0,
        retry_s: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.link, self.executor, self.fence, self.frame = link, executor, fence, frame
        self.record, self.timeout_s, self.retry_s = record, timeout_s, retry_s
        self.clock = clock  # when an arming refusal may be retried
        self.fence_uploaded = False
        self.fence_on = False
        self.fence_noted = False
        self.pilot_noted: str | None = None
        self.disarm_noted: str | None = None  # why, as the autopilot last said it
        self.silent_noted = False
        self._paused_for_silence = False
        self._armed_seen = False
        self._estopped = False
        self._held = False
        self._retry_at = -math.inf
        self._engaging: threading.Thread | None = None

    # -- each step ---------------------------------------------------------------------------

    def drive(
        self, speed_mps: float, turn_rps: float, now: float, outside: bool, done: bool
    ) -> None:
        """One control step: the set-point, or what the rules above say instead.
        `outside`: the Atom's own pose is outside the mission's fence."""
        state = self.link.state()
        if state.heartbeat_s is None:
            return  # not heard yet since start: nothing to drive, nothing lost
        if not self._link_alive(state, now):
            return
        if self._fence_holds(state, now, outside):
            return
        if self._human_has_it(state, now):
            return
        memory = self.executor.memory
        if done:
            if not self._held:
                self._held = True
                self._engage("LOITER")
            return
        if memory.paused:
            return  # the operator's pause, or one of the rules above: nothing to drive
        if state.mode != "GUIDED" or not state.armed:
            if self.clock() >= self._retry_at:
                self.pilot_noted = self.disarm_noted = None
                self._estopped = self._armed_seen = False  # armed from here on by the Atom
                self._engage("GUIDED")  # started, or resumed by the operator
            return
        self.link.drive(speed_mps, turn_rps)

    def _link_alive(self, state: AutopilotState, now: float) -> bool:
        memory = self.executor.memory
        if state.heartbeat_age_s() > self.timeout_s:
            if not self.silent_noted:
                self.silent_noted = True
                self._paused_for_silence = not memory.paused
                memory.paused = True
                log.warning("no heartbeat from the autopilot for %g s: paused", self.timeout_s)
                self.record("autopilot_lost", now, f"no heartbeat for {self.timeout_s:g} s")
            return False
        if self.silent_noted:
            self.silent_noted = False
            still_ours = state.mode == "GUIDED" and state.armed and state.pilot_mode is None
            if self._paused_for_silence and still_ours:
                memory.paused = False
                log.warning("the autopilot answers again, armed in GUIDED: the mission resumes")
                self.record("autopilot_back", now, "resumed: still armed in GUIDED")
            else:
                why = f"{state.mode}, {'armed' if state.armed else 'disarmed'}"
                log.warning("the autopilot answers again (%s): paused for the operator", why)
                self.record("autopilot_back", now, f"paused: {why}")
            self._paused_for_silence = False
        return True

    def _fence_holds(self, state: AutopilotState, now: float, outside: bool) -> bool:
        """True while a breach keeps the Atom's hands off: the autopilot's, or its own."""
        memory = self.executor.memory
        if (state.fence_breached or outside) and not self.fence_noted:
            self.fence_noted = True
            memory.paused = True
            if state.fence_breached:
                log.warning("outside the fence: the autopilot's fence action has the boat")
                self.record("fence", now, f"the autopilot's fence action: {state.mode}")
            else:
                log.warning("outside the fence by the Atom's pose: loitering, paused")
                self.record("fence", now, "the Atom's pose: loitering")
                self._engage("LOITER")
            return True
        if self.fence_noted:
            if memory.paused or state.fence_breached or outside:
                return True  # until the operator resumes, back inside
            self.fence_noted = False
        return False

    def _human_has_it(self, state: AutopilotState, now: float) -> bool:
        memory = self.executor.memory
        if state.armed:
            self._armed_seen = True
        elif self._armed_seen and not self._estopped:
            self._armed_seen = False
            why = state.messages[-1] if state.messages else "no reason given"
            self.disarm_noted = why
            memory.paused = True
            log.warning("disarmed, not by the Atom (%s): paused until an operator resumes", why)
            self.record("disarmed", now, why)
            return True
        if state.pilot_mode is not None and self.pilot_noted != state.pilot_mode:
            self.pilot_noted = state.pilot_mode
            memory.paused = True
            log.warning("the pilot took the boat (%s): the mission is paused", state.pilot_mode)
            self.record("pilot", now, state.pilot_mode)
            return True
        return state.pilot_mode is not None and memory.paused

    # -- the operator's stop -----------------------------------------------------------------

    def estop(self) -> None:
        """Disarm at once, on a thread of its own (it waits for the ACK; the control loop
        must not). Re-armed only when the operator resumes."""
        self._estopped, self._armed_seen = True, False
        link = self.link
        log.warning("emergency stop: disarming the motors")

        def disarm() -> None:
            try:
                link.estop()
            except AutopilotError as exc:
                log.error("emergency stop: %s", exc)

        threading.Thread(target=disarm, name="autopilot-estop", daemon=True).start()

    # -- modes, arming, the fence --------------------------------------------------------------

    def _engage(self, mode: str) -> None:
        """Arm and change mode in the background: each waits for its ACK, and the control
        loop must not. Before the first arming the fence is uploaded and turned on."""
        if self._engaging is not None and self._engaging.is_alive():
            return
        link = self.link

        def engage() -> None:
            try:
                if mode == "GUIDED":
                    self._fence_ready()
                    if not link.state().armed:
                        link.arm()
                link.set_mode(mode)
            except AutopilotError as exc:
                said = link.state().messages
                why = f"{exc}" + (f" ({said[-1]})" if said else "")
                self._retry_at = self.clock() + self.retry_s
                log.warning("autopilot: %s; again in %g s", why, self.retry_s)
                self.record("refused", self.clock(), why[:200])

        self._engaging = threading.Thread(target=engage, name="autopilot-mode", daemon=True)
        self._engaging.start()

    def _fence_ready(self) -> None:
        """The mission's fence uploaded and switched on, read back; `AutopilotError` if not
        (the boat is not armed without it)."""
        if not self.fence_uploaded:
            lonlats = [self.frame.to_lonlat(x, y) for x, y in self.fence.exterior.coords]
            self.link.upload_fence(lonlats[:-1])  # the ring's closing point once
            self.fence_uploaded = True
        if self.fence_on:
            return
        kinds = int(self.link.param("FENCE_TYPE"))
        if not kinds & FENCE_POLYGON:
            self.link.set_param("FENCE_TYPE", float(kinds | FENCE_POLYGON))
        for name, value in FENCE_PARAMETERS.items():
            self.link.set_param(name, value)
        self.fence_on = True
        log.info("the autopilot's fence is on: polygon, breach action RTL")

    # -- what the laptop reads ---------------------------------------------------------------

    def health(self) -> str:
        state = self.link.state()
        age = state.heartbeat_age_s()
        if age > self.timeout_s:
            return "never heard" if math.isinf(age) else f"silent {age:.0f} s"
        if self.fence_noted:
            return f"outside the fence: {state.mode}"
        if self.disarm_noted is not None:
            return f"disarmed by someone else ({self.disarm_noted}): resume to re-arm"
        if state.pilot_mode is not None:
            return f"the pilot has it ({state.pilot_mode})"
        battery = (
            f", battery {state.battery_percent} %" if state.battery_percent is not None else ""
        )
        return f"{state.mode}, {'armed' if state.armed else 'disarmed'}{battery}"
