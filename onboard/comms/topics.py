"""Every topic the boat's processes exchange: key expression, rate, schema.

Keys name the boat (and the execution where it matters); payloads are the JSON of versioned
pydantic schemas from `shared.messages`, whose field names carry their units.
"""

from __future__ import annotations

from dataclasses import dataclass

from pydantic import BaseModel

from shared.messages import (
    COMMAND_TEMPLATE,
    EXECUTION_HISTORY_KEY,
    EXECUTION_STATE_TEMPLATE,
    DepthSounding,
    ExecutionState,
    GlobalPath,
    OperatorCommand,
    SonarReturn,
    ThrustCommand,
    WaterlineScan,
)

__all__ = ["TOPICS", "Topic"]


@dataclass(frozen=True)
class Topic:
    name: str
    key: str  # a template: {boat}, {execution}
    rate_hz: float | None  # None: on event
    schema: type[BaseModel]
    doc: str

    def expr(self, boat: str, execution: int | str = "*") -> str:
        return self.key.format(boat=boat, execution=execution)


TOPICS: dict[str, Topic] = {
    t.name: t
    for t in (
        Topic(
            "state",
            EXECUTION_STATE_TEMPLATE,
            2.0,
            ExecutionState,
            "where the boat is in its policy; to the laptop and the server",
        ),
        Topic(
            "history",
            EXECUTION_HISTORY_KEY,
            None,
            ExecutionState,
            "queryable: every state after ?after_seq=N, for catching up after a link drop",
        ),
        Topic(
            "command",
            COMMAND_TEMPLATE,
            None,
            OperatorCommand,
            "operator commands, signed by the server; unsigned or forged ones are dropped",
        ),
        Topic(
            "global_path",
            "voyageur/boat/{boat}/global_path",
            1.0,
            GlobalPath,
            "the executor's waterway for the local planner",
        ),
        Topic(
            "waterline",
            "voyageur/boat/{boat}/perception/waterline",
            5.0,
            WaterlineScan,
            "jetson -> atom: the camera's waterline in the boat's frame, for the grid",
        ),
        Topic(
            "sonar",
            "voyageur/boat/{boat}/perception/sonar",
            20.0,
            SonarReturn,
            "jetson -> atom: each Ping360 beam after detection and persistence",
        ),
        Topic(
            "depth",
            "voyageur/boat/{boat}/perception/depth",
            2.0,
            DepthSounding,
            "jetson -> atom: the echosounder's depth, for the shallow-water margin",
        ),
        Topic(
            "thrust",
            "voyageur/boat/{boat}/thrust",
            10.0,
            ThrustCommand,
            "atom -> motor driver: surge speed and turn rate; none for 0.5 s stops the motors",
        ),
    )
}
