"""Messages the boat, the server and the field laptop exchange: versioned, units in names.

Fields are only ever added (append-only), with defaults, so an older reader still parses a
newer message; `schema_version` says which fields a writer knew.
"""

from __future__ import annotations

import datetime as dt
import json
from collections.abc import Mapping
from typing import Any, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from shared.errors import PolicyError
from shared.planning.instance import (
    Instance,
    NodeId,
    format_validation_error,
    json_syntax_error,
)
from shared.planning.policy import Policy, policy_sha256

__all__ = [
    "COMMAND_KEY",
    "COMMAND_TEMPLATE",
    "COMMAND_VERSION",
    "EXECUTION_HISTORY_KEY",
    "EXECUTION_STATE_KEY",
    "EXECUTION_STATE_TEMPLATE",
    "EXECUTION_STATE_VERSION",
    "GLOBAL_PATH_VERSION",
    "GOOD_FIX_QUALITIES",
    "PACKAGE_FORMAT_VERSION",
    "CommandName",
    "DepthSounding",
    "EdgePath",
    "EdgeStateName",
    "ExecutionPackage",
    "ExecutionState",
    "ExecutorEvent",
    "ExecutorParameters",
    "GlobalPath",
    "GpsFix",
    "LogLine",
    "MissionFrame",
    "OperatorCommand",
    "PackageExecution",
    "ReplanReport",
    "SonarReturn",
    "ThrustCommand",
    "WaterlineScan",
    "command_key",
    "execution_state_key",
]

EXECUTION_STATE_VERSION = 1
EXECUTION_STATE_KEY = "voyageur/boat/*/execution/*/state"
"""Zenoh key expression of every boat's execution state (JSON `ExecutionState`)."""
EXECUTION_HISTORY_KEY = "voyageur/boat/{boat}/execution/{execution}/history"
"""A boat's queryable of the states it has sent: `?after_seq=N` returns those after N."""


EXECUTION_STATE_TEMPLATE = "voyageur/boat/{boat}/execution/{execution}/state"


def execution_state_key(boat: str, execution_id: int) -> str:
    return EXECUTION_STATE_TEMPLATE.format(boat=boat, execution=execution_id)


EdgeStateName = Literal["ambiguous", "traversable", "blocked"]


class ReplanReport(BaseModel):
    """The boat's latest replan: why, from where, and what came of it. `policy` (the new
    tree) rides along in the first states after it only, so that the server can store it and
    draw it without every state carrying it."""

    model_config = ConfigDict(extra="ignore")

    number: int = Field(ge=1, description="1 for the first replan of the execution")
    reason: str = Field(max_length=300)
    node: str = Field(max_length=100, description="where the new policy starts")
    status: str = Field(max_length=40, description="the solver's: exact, approximate, ...")
    expected_cost_m: float | None = Field(default=None, ge=0)
    seconds: float = Field(default=0.0, ge=0)
    policy_sha256: str | None = Field(default=None, max_length=64)
    dropped_targets: list[str] = Field(default_factory=list, max_length=64)
    policy: dict[str, Any] | None = None


class ExecutionState(BaseModel):
    """Where a boat is in its policy and how its world looks, at one moment."""

    model_config = ConfigDict(extra="ignore")

    schema_version: int = Field(default=EXECUTION_STATE_VERSION, ge=1)
    seq: int = Field(ge=0, le=2**62, description="increases with every state an execution sends")
    time_utc: dt.datetime
    lon: float = Field(ge=-180, le=180)
    lat: float = Field(ge=-90, le=90)
    heading_rad: float = Field(default=0.0, ge=-7, le=7)
    speed_mps: float = Field(default=0.0, ge=0, le=50)
    decision_path: list[str] = Field(
        default_factory=list,
        max_length=64,
        description="outcomes taken so far, e.g. ['9-10:blocked', '5-6:traversable']",
    )
    node: str | None = Field(default=None, description="the graph node last reached")
    edge_states: dict[str, EdgeStateName] = Field(
        default_factory=dict, max_length=64, description="'u-v' -> state"
    )
    timer_edge: str | None = Field(default=None, description="'u-v' being attempted")
    timer_remaining_s: float | None = Field(default=None, ge=0)
    visited_targets: list[str] = Field(default_factory=list, max_length=64)
    mode: str = Field(default="running", max_length=40)
    time_scale: float = Field(
        default=1.0,
        gt=0,
        le=100_000,
        description="the boat's seconds per wall-clock second: 1 on a real boat, the speed-up "
        "of a simulated one (its timer runs that much faster than a watch)",
    )
    health: dict[str, str] = Field(default_factory=dict, max_length=32)
    undecided_edges: list[str] = Field(
        default_factory=list,
        max_length=64,
        description="passages whose attempt the watchdog ended with no good fix to time it "
        "by: taken as blocked, the operator may check them",
    )
    policy_sha256: str | None = Field(
        default=None, max_length=64, description="the policy the boat follows now"
    )
    replan: ReplanReport | None = Field(
        default=None, description="the latest replan on board; none while the package's runs"
    )
    added_targets: list[str] = Field(
        default_factory=list, max_length=64, description="targets an operator added underway"
    )
    last_command_id: int | None = Field(
        default=None,
        ge=1,
        le=2**62,
        description="the newest operator command the boat has received and applied: the "
        "acknowledgement a page shows each command's lifecycle by",
    )


COMMAND_VERSION = 1
COMMAND_KEY = "voyageur/boat/*/execution/*/command"
"""Zenoh key expression of operator commands to boats (JSON `OperatorCommand`)."""


COMMAND_TEMPLATE = "voyageur/boat/{boat}/execution/{execution}/command"


def command_key(boat: str, execution_id: int) -> str:
    return COMMAND_TEMPLATE.format(boat=boat, execution=execution_id)


CommandName = Literal["pause", "resume", "return_home", "mark_blocked", "estop", "add_target"]
"""`estop`: stop now; on an autopilot the motors are disarmed at once (the mission pauses
until `resume`)."""


class OperatorCommand(BaseModel):
    """An operator's command to a boat; `id` increases per server, so a boat applies each once."""

    model_config = ConfigDict(extra="ignore")

    schema_version: int = Field(default=COMMAND_VERSION, ge=1)
    id: int = Field(ge=1)
    execution_id: int = Field(ge=1)
    command: CommandName
    edge: str | None = Field(
        default=None, max_length=100, description="'u-v' for mark_blocked; the current edge if none"
    )
    node: str | None = Field(
        default=None, max_length=100, description="the graph node add_target makes a target"
    )
    issued_at: dt.datetime
    issued_by: str = Field(default="", max_length=200)
    signature: str | None = Field(
        default=None, max_length=200, description="base64 Ed25519 signature by the server"
    )


GLOBAL_PATH_VERSION = 1


class GlobalPath(BaseModel):
    """The executor's order to the local planner: follow this waterway (or hold, or stop)."""

    model_config = ConfigDict(extra="ignore")

    schema_version: int = Field(default=GLOBAL_PATH_VERSION, ge=1)
    mode: Literal["follow", "hold", "stop"]
    points_lonlat: list[tuple[float, float]] = Field(default_factory=list, max_length=10_000)
    speed_mps: float = Field(default=0.0, ge=0, le=10)


class GpsFix(BaseModel):
    """A position fix as the executor saw it, in the mission's local frame (for logs)."""

    model_config = ConfigDict(extra="ignore")

    schema_version: int = Field(default=1, ge=1)
    time_s: float = Field(description="the boat's monotonic clock")
    x_m: float
    y_m: float
    quality: int = Field(ge=0, le=9, description="NMEA GGA fix quality")
    hdop: float = Field(ge=0)
    heading_rad: float
    speed_mps: float


EventKind = Literal[
    "stuck", "pilot", "disarmed", "autopilot_lost", "autopilot_back", "battery", "fence", "refused"
]


class ExecutorEvent(BaseModel):
    """Something the executor was told besides fixes and commands (for logs and replay):
    `stuck`, the local stack gave up on the leg it was sailing; `pilot`, a pilot took the
    boat with the autopilot's mode switch, `disarmed`, someone but the Atom disarmed it (an RC
    switch, a ground station), and `autopilot_lost`, its heartbeat stopped (all pause the
    mission); `autopilot_back`, its heartbeat returned; `battery`, too little left for more
    than the way home; `fence`, the boat outside its fence (paused: the autopilot's fence
    action has it); `refused`, the autopilot refused a command (its reason in `detail`)."""

    model_config = ConfigDict(extra="ignore")

    schema_version: int = Field(default=1, ge=1)
    time_s: float = Field(description="the boat's monotonic clock")
    kind: EventKind
    detail: str = Field(default="", max_length=200, description="e.g. the pilot's mode")


class LogLine(BaseModel):
    """One line of a process's log, as JSON lines on its stderr and the `log` topic of its
    MCAP recording."""

    model_config = ConfigDict(extra="ignore")

    schema_version: int = Field(default=1, ge=1)
    time: str = Field(description="UTC, ISO 8601 with milliseconds")
    level: Literal["DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL"]
    logger: str = Field(description="the module that logged it")
    message: str
    error: str | None = Field(default=None, description="the exception and its traceback")


class WaterlineScan(BaseModel):
    """The camera's waterline as the Jetson's perception node saw it, in the boat's frame
    (x ahead, y to port, metres from the camera): where obstacles meet the water, and the
    far ends of the columns that saw open water up to the range limit."""

    model_config = ConfigDict(extra="ignore")

    schema_version: int = Field(default=1, ge=1)
    time_s: float = Field(description="the Jetson's monotonic clock")
    frame_index: int = Field(ge=0)
    obstacle_points_m: list[tuple[float, float]] = Field(default_factory=list, max_length=4096)
    free_points_m: list[tuple[float, float]] = Field(default_factory=list, max_length=4096)
    water_fraction: float = Field(ge=0, le=1)
    segment_ms: float = Field(ge=0)
    track_ms: float = Field(ge=0)


class SonarReturn(BaseModel):
    """One Ping360 beam after detection: a confirmed obstacle's range, or how far it is
    clear (up to where an unconfirmed return began)."""

    model_config = ConfigDict(extra="ignore")

    schema_version: int = Field(default=1, ge=1)
    time_s: float
    angle_rad: float = Field(description="from the bow, counter-clockwise")
    max_range_m: float = Field(gt=0)
    obstacle_range_m: float | None = Field(default=None, ge=0)
    clear_to_m: float = Field(ge=0)


class DepthSounding(BaseModel):
    """The Ping1D's depth under the boat; None when its confidence was too low."""

    model_config = ConfigDict(extra="ignore")

    schema_version: int = Field(default=1, ge=1)
    time_s: float
    depth_m: float | None = Field(default=None, ge=0)


class ThrustCommand(BaseModel):
    """The local stack's order to the motor driver, 10 times a second: surge speed and turn
    rate. A driver that hears none for half a second stops the motors (a dead Atom PC, a cut
    cable: the boat drifts, it does not run on)."""

    model_config = ConfigDict(extra="ignore")

    schema_version: int = Field(default=1, ge=1)
    time_s: float = Field(description="the Atom's monotonic clock")
    speed_mps: float = Field(ge=-2, le=5)
    turn_rps: float = Field(ge=-3, le=3)
    mode: str = Field(description="track, hold, evade, stuck, arrived; stop when done")


GOOD_FIX_QUALITIES = frozenset({1, 2, 4, 5})
"""NMEA GGA fix qualities that measure a position: GPS, DGPS, RTK fixed and float. Not 0 (no
fix), 3 (PPS), 6 (dead reckoning: the receiver's guess), 7 (manual) or 8 (simulation)."""


class ExecutorParameters(BaseModel):
    """How the executor decides: arrival, the timer of an uncertain passage, which fixes it
    trusts. The server writes them into the execution package; a boat may override any of
    them (`voyageur onboard sim --executor KEY=VALUE`)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    arrival_radius_m: float = Field(default=4.0, gt=0, description="a fix this near has arrived")
    leave_radius_m: float = Field(
        default=8.0, gt=0, description="once inside, a fix stays inside up to this far"
    )
    confirm_fixes: int = Field(
        default=2, ge=1, description="consecutive good fixes inside the radius that confirm arrival"
    )
    max_hdop: float = Field(default=5.0, gt=0, description="a fix with a larger HDOP is poor")
    max_speed_mps: float = Field(
        default=3.0,
        gt=0,
        description="a fix farther from the last accepted one than this speed (plus the "
        "jump allowance) could carry the boat is an outlier, rejected and counted",
    )
    jump_allowance_m: float = Field(
        default=8.0, ge=0, description="GPS noise allowed on top of the speed gate"
    )
    nominal_speed_mps: float = Field(default=1.0, gt=0, description="the boat's cruise speed")
    timer_factor: float = Field(
        default=2.0, ge=1, description="an attempt may take this many times its nominal time"
    )
    timer_margin_s: float = Field(default=30.0, ge=0, description="plus this, for the timer")
    max_fix_gap_s: float = Field(
        default=2.0,
        gt=0,
        description="the timer counts at most this much between two good fixes: time with no "
        "good fix never decides a passage",
    )
    watchdog_s: float = Field(
        default=600.0,
        gt=0,
        description="an attempt whose timer has not advanced for this long (no good fix where "
        "it must run) ends undecided: the boat goes back and takes the blocked branch",
    )
    sample_hold_s: float = Field(default=60.0, ge=0, description="the hold at each target")
    save_every_s: float = Field(default=1.0, gt=0, description="the state file's period")
    sure_leg_factor: float = Field(
        default=3.0,
        ge=0,
        description="a leg the policy takes as open that takes this many times its nominal "
        "time (plus timer_margin_s, good-fix time only) is blocked: the boat goes back and "
        "replans; 0 never gives up on one",
    )
    replan_time_limit_s: float = Field(
        default=2.0, gt=0, description="the solver's time on board (it stops the boat meanwhile)"
    )

    def overridden(self, overrides: Mapping[str, Any]) -> ExecutorParameters:
        """These parameters with a boat's overrides, validated together."""
        try:
            return ExecutorParameters.model_validate({**self.model_dump(), **overrides})
        except ValidationError as exc:
            raise PolicyError(format_validation_error(exc, "executor parameters")) from None


PACKAGE_FORMAT_VERSION: Literal[1] = 1


class PackageExecution(BaseModel):
    """Which execution a package is for, as the server announced it."""

    model_config = ConfigDict(extra="ignore")

    id: int = Field(ge=1)
    boat: str = Field(min_length=1, max_length=200)
    policy_id: int = Field(ge=1)
    policy_sha256: str = Field(pattern=r"^[0-9a-f]{64}$")
    status: str = "active"


class MissionFrame(BaseModel):
    """The boat's local frame: metres east and north of an origin on a tangent plane. Nodes
    with lon, lat are placed through it; nodes with only x, y are taken as metres in it."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    origin_lon: float = Field(ge=-180, le=180, allow_inf_nan=False)
    origin_lat: float = Field(ge=-90, le=90, allow_inf_nan=False)
    nodes_crs: str | None = Field(
        default=None,
        max_length=200,
        description="the CRS of the instance's x, y when they are not this frame's (the "
        "graph's UTM zone); the boat then places nodes by lon, lat",
    )


class EdgePath(BaseModel):
    """The waterway of one graph edge as the graph drew it, WGS84 (lon, lat)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    u: NodeId
    v: NodeId
    lonlat: list[tuple[float, float]] = Field(min_length=2, max_length=100_000)

    @classmethod
    def from_graph_geojson(cls, graph: Mapping[str, Any] | None) -> list[EdgePath]:
        """The edge paths of a lake graph's GeoJSON (`server.graph`: LineStrings with u, v)."""
        out: list[EdgePath] = []
        for feature in (graph or {}).get("features", []):
            props = feature.get("properties") or {}
            geometry = feature.get("geometry") or {}
            if geometry.get("type") == "LineString" and "u" in props and "v" in props:
                out.append(cls(u=props["u"], v=props["v"], lonlat=geometry["coordinates"]))
        return out


class ExecutionPackage(BaseModel):
    """Everything a boat needs to run an execution with no link: written by the server,
    verified and cached by the boat, read by the executor, the simulator and replay.

    `policy_sha256` is the policy's canonical hash (`policy_sha256`); `parse` refuses a
    package whose policy does not hash to it, or whose hash is not the one announced.
    """

    model_config = ConfigDict(extra="forbid")

    format_version: Literal[1] = PACKAGE_FORMAT_VERSION
    execution: PackageExecution
    policy_sha256: str = Field(pattern=r"^[0-9a-f]{64}$")
    policy: Policy
    instance: Instance
    frame: MissionFrame | None = Field(
        description="None when the nodes have no place on Earth (the boat needs --origin)"
    )
    paths: list[EdgePath] = Field(default_factory=list, description="each edge's waterway")
    executor: ExecutorParameters = Field(default_factory=ExecutorParameters)

    @model_validator(mode="after")
    def _check_hash(self) -> Self:
        actual = policy_sha256(self.policy)
        if actual != self.policy_sha256:
            raise ValueError(
                f"the policy hashes to {actual[:16]}…, not the package's "
                f"{self.policy_sha256[:16]}…; the package is corrupt: fetch it again"
            )
        if self.execution.policy_sha256 != self.policy_sha256:
            raise ValueError("execution.policy_sha256 differs from the package's policy_sha256")
        return self

    @classmethod
    def build(
        cls,
        execution: PackageExecution,
        policy: Policy,
        instance: Instance,
        *,
        frame: MissionFrame | None = None,
        paths: list[EdgePath] | None = None,
        executor: ExecutorParameters | None = None,
    ) -> ExecutionPackage:
        """A package for `execution`; the frame defaults to one at the start node's lon, lat."""
        if frame is None:
            start = next(n for n in instance.nodes if n.id == instance.start)
            if start.lon is not None and start.lat is not None:
                crs = instance.model_extra.get("crs") if instance.model_extra else None
                frame = MissionFrame(
                    origin_lon=float(start.lon),
                    origin_lat=float(start.lat),
                    nodes_crs=str(crs) if crs is not None else None,
                )
        return cls(
            execution=execution,
            policy_sha256=policy_sha256(policy),
            policy=policy,
            instance=instance,
            frame=frame,
            paths=paths or [],
            executor=executor or ExecutorParameters(),
        )

    @classmethod
    def parse(cls, data: str | bytes, where: str = "package") -> ExecutionPackage:
        """Validate a package's JSON once, at load: one line naming the field on failure."""
        try:
            document = json.loads(data)
        except json.JSONDecodeError as exc:
            raise PolicyError(f"{where}: {json_syntax_error(exc)}") from None
        if isinstance(document, dict) and "execution" not in document and "nodes" in document:
            raise PolicyError(
                f"{where}: a PCCTP instance, not an execution package; fetch the package with "
                "`voyageur onboard fetch`, or sail the instance with `voyageur sim run --instance`"
            )
        try:
            return cls.model_validate_json(data)
        except ValidationError as exc:
            raise PolicyError(f"{where}: {format_validation_error(exc, 'package')}") from None
