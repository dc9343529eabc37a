"""The executor's memory, saved atomically so that a kill -9 or a battery change loses nothing.

Everything the executor needs to resume at the exact decision is here: the outcomes learnt
so far (which fix the decision in the policy tree), the phase and leg within it, the timer's
used time, the sampling hold left, visited targets and edge states. It is written to a
temporary file, flushed to disk and renamed over the old one: the file on disk is always
either the previous state or the new one.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from shared.errors import PolicyError
from shared.messages import EdgeStateName

__all__ = ["MEMORY_VERSION", "ExecutionMemory", "Phase", "StateStore"]

MEMORY_VERSION = 1
Phase = Literal["travel", "attempt", "return", "retreat", "hold", "homing", "done"]


class ExecutionMemory(BaseModel):
    model_config = ConfigDict(extra="ignore")

    schema_version: int = MEMORY_VERSION
    policy_sha256: str
    outcomes: list[str] = Field(default_factory=list, description="'u-v:traversable', in order")
    phase: Phase = "travel"
    paused: bool = False
    leg: int = Field(default=1, description="index in the decision's path of the node ahead")
    node: str | None = Field(default=None, description="the node last reached")
    edge_states: dict[str, EdgeStateName] = Field(default_factory=dict)
    timer_used_s: float = 0.0
    timer_limit_s: float | None = None
    timer_stalled_s: float = Field(
        default=0.0, description="time on the attempt since its timer last advanced"
    )
    hold_left_s: float = 0.0
    visited: list[str] = Field(default_factory=list)
    route: list[str] = Field(default_factory=list, description="nodes reached, in order")
    homing_route: list[str] = Field(default_factory=list)
    edge_evidence: dict[str, str] = Field(
        default_factory=dict, description="'u-v' -> what decided it: timer, stuck, operator..."
    )
    undecided: list[str] = Field(
        default_factory=list, description="passages the watchdog ended (taken as blocked)"
    )
    leg_used_s: float = Field(
        default=0.0, description="good-fix time on the leg being sailed, for sure_leg_factor"
    )
    retreat: list[str] = Field(
        default_factory=list, description="[far, near]: back from a leg found blocked"
    )
    retreat_then: Literal["replan", "home"] = "replan"
    pending_replan: str | None = Field(
        default=None, description="why the boat replans at the next node it reaches"
    )
    policy: dict[str, Any] | None = Field(
        default=None, description="the policy replanned on board; None: the package's"
    )
    replans: list[dict[str, Any]] = Field(default_factory=list)
    replan_seq: int = Field(default=0, description="the seq of the first state after a replan")
    added_targets: list[str] = Field(default_factory=list)
    last_command_id: int = 0
    seq: int = 0
    distance_m: float = 0.0
    elapsed_s: float = 0.0


class StateStore:
    """One JSON file of the execution's memory."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def load(self, policy_sha256: str) -> ExecutionMemory | None:
        """The saved memory of this policy's execution, or None to start afresh."""
        if not self.path.exists():
            return None
        memory = ExecutionMemory.model_validate_json(self.path.read_bytes())
        if memory.policy_sha256 != policy_sha256:
            raise PolicyError(
                f"{self.path} holds the state of another policy ({memory.policy_sha256[:12]}); "
                "finish or archive that execution before starting this one"
            )
        return memory

    def save(self, memory: ExecutionMemory) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.name}.tmp")
        with open(tmp, "wb") as f:
            f.write(memory.model_dump_json().encode())
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
