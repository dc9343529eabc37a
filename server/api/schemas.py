"""Request and response bodies of the API."""

from __future__ import annotations

import datetime as dt
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from server.graph.build import GraphParameters
from server.studies import StudySpec
from shared.planning.solve import SolverParameters

__all__ = [
    "ComparisonJobIn",
    "GraphOut",
    "InstanceOut",
    "JobOut",
    "LakeJobIn",
    "PlanJobIn",
    "PolicyOut",
    "StudyIn",
    "StudyOut",
]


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


class LakeJobIn(BaseModel):
    """Fetch -> mask -> graph for an area, as a job."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field(default="", max_length=200)
    bbox: tuple[float, float, float, float] | None = Field(
        default=None, description="west, south, east, north in degrees"
    )
    area: dict[str, Any] | None = Field(default=None, description="a GeoJSON polygon")
    years: list[int] = Field(
        default_factory=lambda: [2018, 2019, 2020, 2021, 2022], min_length=1, max_length=30
    )
    month: int = Field(default=6, ge=1, le=12)
    day: int = Field(default=1, ge=1, le=28)
    days: int = Field(default=30, ge=1, le=366)
    max_cloud_cover: float = Field(default=30.0, ge=0, le=100)
    min_valid_fraction: float = Field(default=0.5, ge=0, le=1)
    catalog: str | None = Field(
        default=None, description="a static STAC catalogue on the server, under an allowed root"
    )
    stac_url: str | None = Field(default=None, max_length=500)
    start: tuple[float, float]
    targets: list[tuple[float, float]] = Field(min_length=1, max_length=12)
    graph: GraphParameters = Field(default_factory=GraphParameters)


class GraphOut(BaseModel):
    id: int
    job_id: int | None
    instance_id: int
    bounds: list[float]
    summary: dict[str, Any]
    geojson: dict[str, Any]


class ComparisonJobIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    instance_id: int = Field(ge=1, le=2**63 - 1)
    time_limit_s: float | None = Field(
        default=None, gt=0, le=3600, description="PCCTP's search budget"
    )
