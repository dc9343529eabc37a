"""The preflight check (`voyageur onboard check --config boat.yaml --package package.json`):
everything that must hold before a boat leaves the shore, in one table.

Each check is `ok`, `warn` (sail, but know it) or `fail` (a mission would not work): the
package (its format and hash), the position (the autopilot's heartbeat, mode and GPS fix and
HDOP; or the NMEA GPS's), the battery against the policy's expected travel with the reserve,
each configured sensor's stream rate (heard on the boat's Zenoh endpoints for a few seconds)
and how steadily the Jetson's stamps arrive (its clock against this one), and the free disk
for logs and a writable state folder.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from onboard.config import BoatConfig
from shared.errors import VoyageurError
from shared.messages import ExecutionPackage, ExecutorParameters

__all__ = ["Check", "blocking", "preflight"]

Status = Literal["ok", "warn", "fail"]

# The least rate (Hz) at which each perception stream is worth sailing on.
STREAMS = {"waterline": ("camera", 2.0), "sonar": ("ping360", 5.0), "depth": ("ping1d", 1.0)}


@dataclass(frozen=True)
class Check:
    name: str
    status: Status
    detail: str


def blocking(checks: list[Check]) -> list[Check]:
    return [c for c in checks if c.status == "fail"]


def _package(path: Path) -> tuple[Check, ExecutionPackage | None]:
    from onboard.comms.package import load_package

    try:
        package = load_package(path)
    except VoyageurError as exc:
        return Check("package", "fail", str(exc)), None
    detail = (
        f"execution {package.execution.id} for {package.execution.boat}, hash verified, "
        f"expected travel {package.policy.expected_cost / 1000:.2f} km"
    )
    return Check("package", "ok", detail), package


def _autopilot(config: BoatConfig, package: ExecutionPackage | None) -> list[Check]:
    from onboard.hardware.mavlink import AutopilotError, AutopilotLink, signing_key

    assert config.autopilot is not None
    passphrase = config.signing_passphrase()
    try:
        link = AutopilotLink(
            config.autopilot.endpoint,
            baud=config.autopilot.baud,
            key=signing_key(passphrase) if passphrase else None,
        )
    except AutopilotError as exc:
        return [Check("autopilot", "fail", str(exc))]
    try:
        try:
            link.wait_heartbeat(5.0)
        except AutopilotError as exc:
            return [Check("autopilot", "fail", str(exc))]
        time.sleep(1.5)  # the first second of telemetry: fix, battery
        state = link.state()
    finally:
        link.close()
    armable = {True: ", armable", False: ", NOT armable", None: ""}[state.prearm_ok]
    prearm = [t for t in state.messages if t.startswith("PreArm")]
    status: Status = "fail" if state.prearm_ok is False else "warn" if state.armed else "ok"
    checks = [
        Check(
            "autopilot",
            status,
            f"heartbeat, mode {state.mode}, {'ARMED' if state.armed else 'disarmed'}{armable}"
            + (" (armed before the mission: check who armed it)" if state.armed else "")
            + (f": {prearm[-1]}" if state.prearm_ok is False and prearm else ""),
        )
    ]
    max_hdop = _max_hdop(config, package)
    if state.fix_type < 3:
        checks.append(Check("gps", "fail", f"no 3D fix (fix type {state.fix_type})"))
    else:
        hdop = state.hdop if state.hdop is not None else math.inf
        checks.append(
            Check(
                "gps",
                "ok" if hdop <= max_hdop else "warn",
                f"3D fix, HDOP {hdop:.1f} (fixes count up to {max_hdop:g}), "
                f"{state.satellites} satellites",
            )
        )
    checks.append(_battery(config, package, state.battery_percent))
    return checks


def _battery(config: BoatConfig, package: ExecutionPackage | None, percent: int | None) -> Check:
    if percent is None:
        return Check("battery", "warn", "the autopilot reports no battery")
    if config.battery is None or package is None:
        return Check("battery", "ok", f"{percent} % (no capacity configured: not weighed)")
    km = package.policy.expected_cost / 1000
    b = config.battery
    needed = km * b.wh_per_km * 1.5 + b.capacity_wh * b.reserve_percent / 100
    left = b.capacity_wh * percent / 100
    status: Status = "ok" if left >= needed else "fail"
    return Check(
        "battery",
        status,
        f"{percent} % ({left:.0f} Wh); the mission's {km:.2f} km with its margin and the "
        f"{b.reserve_percent:g} % reserve need {needed:.0f} Wh",
    )


def _nmea(config: BoatConfig, package: ExecutionPackage | None, listen_s: float) -> Check:
    from onboard.executor.mission import MissionMap
    from onboard.hardware.gps import GpsPort
    from onboard.hardware.nmea import NmeaGps

    assert config.gps is not None
    if package is None:
        return Check("gps", "fail", "no package to place the fixes in")
    frame = MissionMap.from_package(package, config.origin).frame
    if frame is None:
        return Check("gps", "fail", "the package is in metres: set origin in the config")
    try:
        port = GpsPort(config.gps.port)
    except (OSError, ValueError, VoyageurError) as exc:
        return Check("gps", "fail", f"{config.gps.port}: {exc}")
    nmea, best = NmeaGps(frame), None
    try:
        end = time.monotonic() + listen_s
        while time.monotonic() < end:
            for line in port.lines():
                fix = nmea.feed(line)
                if fix is not None and (best is None or fix.quality >= best.quality):
                    best = fix
            time.sleep(0.05)
    finally:
        port.close()
    if best is None:
        return Check("gps", "fail", f"no NMEA fix heard in {listen_s:g} s on {config.gps.port}")
    if best.quality == 0 or math.isnan(best.x):
        return Check("gps", "fail", "the GPS sends sentences but has no fix")
    max_hdop = _max_hdop(config, package)
    status: Status = "ok" if best.hdop <= max_hdop else "warn"
    return Check(
        "gps",
        status,
        f"fix quality {best.quality}, HDOP {best.hdop:.1f} (fixes count up to {max_hdop:g})",
    )


def _max_hdop(config: BoatConfig, package: ExecutionPackage | None) -> float:
    """The HDOP the executor will trust on this boat: the package's, with the boat's
    overrides (the limit the mission's fixes are judged by, not a fixed 5)."""
    base = package.executor if package is not None else ExecutorParameters()
    return base.overridden(config.executor).max_hdop


def _streams(config: BoatConfig, listen_s: float) -> list[Check]:
    """Each configured sensor's stream, heard on the boat's Zenoh endpoints."""
    wanted = {
        topic: (sensor, rate)
        for topic, (sensor, rate) in STREAMS.items()
        if getattr(config.sensors, sensor) is not None
    }
    if not wanted:
        return [Check("sensors", "warn", "none configured: the local stack sails blind")]
    import zenoh

    from onboard.comms.topics import TOPICS
    from shared.zenoh_link import ZenohTls, zenoh_config

    z = config.zenoh
    tls = ZenohTls(z.tls_dir, "atom") if z.tls_dir is not None else None
    session = zenoh.open(zenoh_config(list(z.listen), list(z.connect), z.mode, tls))
    counts = dict.fromkeys(wanted, 0)
    delays: list[float] = []  # arrival on this clock minus the Jetson's stamp
    subscribers = []
    try:
        for topic in wanted:

            def heard(sample: Any, topic: str = topic) -> None:
                counts[topic] += 1
                try:
                    stamp = json.loads(sample.payload.to_bytes())["time_s"]
                    delays.append(time.monotonic() - float(stamp))
                except (ValueError, KeyError, TypeError):
                    pass

            subscribers.append(session.declare_subscriber(TOPICS[topic].expr(config.boat), heard))
        time.sleep(listen_s)
    finally:
        for s in subscribers:
            s.undeclare()  # type: ignore[no-untyped-call]
        session.close()  # type: ignore[no-untyped-call]
    checks = []
    for topic, (sensor, least) in wanted.items():
        rate = counts[topic] / listen_s
        status: Status = "ok" if rate >= least else "fail"
        checks.append(Check(sensor, status, f"{topic} at {rate:.1f} Hz (at least {least:g} Hz)"))
    checks.append(_clock(delays))
    return checks


def _clock(delays: list[float]) -> Check:
    """The Jetson's clock against this one: the offset is the least delay; the spread above
    it is how stale a message may be when its stamp is mapped (`onboard.local.clock`)."""
    if len(delays) < 5:
        return Check("clock", "warn", "too few stamped messages to learn the Jetson's clock")
    spread_ms = (sorted(delays)[int(0.95 * (len(delays) - 1))] - min(delays)) * 1000
    status: Status = "ok" if spread_ms <= 100 else "warn"
    return Check(
        "clock",
        status,
        f"Jetson offset learnt from {len(delays)} messages; 95 % arrive within "
        f"{spread_ms:.0f} ms of the fastest",
    )


def _disk(config: BoatConfig) -> list[Check]:
    checks = []
    state = config.state_dir
    try:
        state.mkdir(parents=True, exist_ok=True)
        probe = state / ".preflight"
        probe.write_text("ok", encoding="utf-8")
        probe.unlink()
        checks.append(Check("state", "ok", f"{state} is writable"))
    except OSError as exc:
        checks.append(Check("state", "fail", f"{state}: {exc.strerror}; the boat cannot resume"))
    logs = config.log_dir
    if logs is None:
        checks.append(Check("logs", "warn", "no log_dir: nothing is recorded"))
        return checks
    where = logs if logs.exists() else next((p for p in logs.parents if p.exists()), Path("/"))
    free_mb = shutil.disk_usage(where).free / 1e6
    status: Status = "ok" if free_mb >= config.min_free_log_mb else "fail"
    checks.append(
        Check(
            "logs",
            status,
            f"{free_mb:,.0f} MB free for {logs} (at least {config.min_free_log_mb:,.0f} MB)",
        )
    )
    return checks


def preflight(config: BoatConfig, package_path: Path, *, listen_s: float = 3.0) -> list[Check]:
    """Every check, in the order a person reads them."""
    check, package = _package(package_path)
    checks = [check]
    if package is not None and package.execution.boat != config.boat:
        checks.append(
            Check(
                "boat",
                "fail",
                f"the package is for {package.execution.boat}, this boat is {config.boat}",
            )
        )
    checks += (
        _autopilot(config, package) if config.autopilot else [_nmea(config, package, listen_s)]
    )
    checks += _streams(config, listen_s)
    checks += _disk(config)
    return checks
