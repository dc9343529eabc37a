"""Request and response bodies of boats, executions, their states and operator commands."""

from __future__ import annotations

import datetime as dt
import re
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

from server.api.schemas import BodyId
from shared.inputs import EDGE_PATTERN, EdgeName, NodeName, StrictInput, misnamed
from shared.messages import CommandName, ExecutionState

_EDGE = re.compile(EDGE_PATTERN)

__all__ = [
    "BoatIn",
    "BoatOut",
    "CommandIn",
    "ExecutionIn",
    "ExecutionOut",
    "LiveAuth",
    "ReplanOut",
    "StatesIn",
]


class BoatIn(StrictInput):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1, max_length=200, pattern=r"^[A-Za-z0-9_.\-]+$")


class BoatOut(BaseModel):
    id: int
    name: str


class ExecutionIn(StrictInput):
    model_config = ConfigDict(extra="forbid")
    boat: str = Field(min_length=1, max_length=200)
    policy_id: BodyId


class ExecutionOut(BaseModel):
    id: int
    boat: str
    policy_id: int
    policy_sha256: str = Field(description="what the boat checks the policy against")
    status: str
    started_at: dt.datetime | None = None
    last_seq: int | None = None
    mode: str | None = Field(
        default=None, description="the mode of the newest state: running, attempt, done..."
    )


class StatesIn(StrictInput):
    model_config = ConfigDict(extra="forbid")
    states: list[ExecutionState] = Field(min_length=1, max_length=1000)

    @model_validator(mode="after")
    def _node_names(self) -> StatesIn:
        """The nodes and edges a state names are names (no markup for a page to render)."""
        for i, state in enumerate(self.states):
            nodes = [state.node, *state.visited_targets, *state.added_targets]
            edges = [state.timer_edge, *state.edge_states, *state.undecided_edges]
            bad = misnamed(n for n in nodes if n is not None) + [
                e for e in edges if e is not None and not _EDGE.match(e)
            ]
            if bad:
                raise ValueError(
                    f"states[{i}] names {bad[0]!r}: nodes are 1 to 64 letters, digits, '_' "
                    "or '.', edges two of them joined by '-'"
                )
        return self


class LiveAuth(StrictInput):
    """The first message of a live stream: the caller's token (null on a public-read server)."""

    model_config = ConfigDict(extra="forbid")
    token: str | None = Field(default=None, max_length=500)


class CommandIn(StrictInput):
    model_config = ConfigDict(extra="forbid")
    command: CommandName
    edge: EdgeName | None = Field(
        default=None, description="'u-v' for mark_blocked; the edge being tried when none"
    )
    node: NodeName | None = Field(
        default=None,
        description="add_target: the graph node to sample too (the boat replans for it)",
    )

    @model_validator(mode="after")
    def _node_for_add_target(self) -> CommandIn:
        if self.command == "add_target" and self.node is None:
            raise ValueError('add_target needs the node to add: give node, e.g. "9"')
        if self.command != "add_target" and self.node is not None:
            raise ValueError(f"node is for add_target only, not {self.command}")
        return self


class ReplanOut(BaseModel):
    """A policy the boat solved on board, with its branches to draw."""

    number: int
    reason: str
    node: str
    status: str
    expected_cost_m: float | None
    policy_sha256: str
    dropped_targets: list[str]
    received_at: dt.datetime
    policy: dict[str, Any]
    branches: dict[str, Any] | None = Field(
        description="every branch as a geotagged route (GeoJSON), when the nodes have lon, lat"
    )
