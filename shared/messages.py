"""Messages the boat, the server and the field laptop exchange: versioned, units in names.

Fields are only ever added (append-only), with defaults, so an older reader still parses a
newer message; `schema_version` says which fields a writer knew.
"""

from __future__ import annotations

import datetime as dt
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "COMMAND_KEY",
    "COMMAND_TEMPLATE",
    "COMMAND_VERSION",
    "EXECUTION_HISTORY_KEY",
    "EXECUTION_STATE_KEY",
    "EXECUTION_STATE_TEMPLATE",
    "EXECUTION_STATE_VERSION",
    "GLOBAL_PATH_VERSION",
    "CommandName",
    "DepthSounding",
    "EdgeStateName",
    "ExecutionState",
    "GlobalPath",
    "GpsFix",
    "OperatorCommand",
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
    health: dict[str, str] = Field(default_factory=dict, max_length=32)


COMMAND_VERSION = 1
COMMAND_KEY = "voyageur/boat/*/execution/*/command"
"""Zenoh key expression of operator commands to boats (JSON `OperatorCommand`)."""


COMMAND_TEMPLATE = "voyageur/boat/{boat}/execution/{execution}/command"


def command_key(boat: str, execution_id: int) -> str:
    return COMMAND_TEMPLATE.format(boat=boat, execution=execution_id)


CommandName = Literal["pause", "resume", "return_home", "mark_blocked"]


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
