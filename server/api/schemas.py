"""Request and response bodies of the API."""

from __future__ import annotations

import datetime as dt
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from server.studies import StudySpec
from shared.planning.solve import SolverParameters

__all__ = ["InstanceOut", "JobOut", "PlanJobIn", "PolicyOut", "StudyIn", "StudyOut"]


class InstanceOut(BaseModel):
    id: int
    name: str
    targets: int
    stochastic_edges: int
    created_at: dt.datetime
    document: dict[str, Any] | None = None


class PlanJobIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    instance_id: int = Field(ge=1, le=2**63 - 1)
    parameters: SolverParameters = Field(default_factory=SolverParameters)
    time_limit_s: float | None = Field(
        default=None, gt=0, description="the job is stopped (failed) after this long"
    )


class JobOut(BaseModel):
    id: int
    kind: str
    status: str
    progress: float
    message: str
    attempts: int
    params: dict[str, Any]
    time_limit_s: float | None
    result: dict[str, Any] | None
    error: str | None
    created_at: dt.datetime
    started_at: dt.datetime | None
    finished_at: dt.datetime | None


class PolicyOut(BaseModel):
    id: int
    instance_id: int
    job_id: int | None
    status: str
    expected_cost: float
    lower_bound: float
    document: dict[str, Any]
    statistics: dict[str, Any]


class StudyIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    suite: StudySpec = Field(default_factory=StudySpec)
    processes: int = Field(default=2, ge=1, le=64, description="local processes for the study")
    time_limit_s: float | None = Field(default=None, gt=0, description="per instance")


class StudyOut(BaseModel):
    id: int
    job_id: int | None
    spec: dict[str, Any]
    summary: dict[str, Any]
