"""Request and response bodies of the API."""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from server.graph.build import GraphParameters
from server.jobs.params import SceneSearch
from server.studies import StudySpec
from shared.planning.solve import SolverParameters

__all__ = [
    "AreaIn",
    "AreaOut",
    "BodyId",
    "ComparisonJobIn",
    "GraphOut",
    "ImageryQueryIn",
    "ImageryRunOut",
    "InstanceOut",
    "JobOut",
    "LakeJobIn",
    "MissionIn",
    "MissionOut",
    "MissionPlanIn",
    "MissionPlanOut",
    "PlanJobIn",
    "PolicyOut",
    "SnapIn",
    "StudyIn",
    "StudyOut",
]


BodyId = Annotated[int, Field(strict=True, ge=1, le=2**63 - 1, description="a row id")]
"""A row id in a request body: an integer (never true/false), within the id column."""


class InstanceOut(BaseModel):
    id: int
    name: str
    targets: int
    stochastic_edges: int
    created_at: dt.datetime
    document: dict[str, Any] | None = None
    warnings: list[str] = Field(
        default_factory=list,
        description="edges whose cost disagrees with the node coordinates (a waterway is "
        "never shorter than the straight line): the plan's expected cost will mislead",
    )


class PlanJobIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    instance_id: BodyId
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
    graph_id: int | None = Field(default=None, description="the lake graph it was solved on")


class StudyIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    suite: StudySpec = Field(default_factory=StudySpec)
    processes: int = Field(
        strict=True, default=2, ge=1, le=64, description="local processes for the study"
    )
    time_limit_s: float | None = Field(default=None, gt=0, description="per instance")


class StudyOut(BaseModel):
    id: int
    job_id: int | None
    spec: dict[str, Any]
    summary: dict[str, Any]


class ImageryQueryIn(SceneSearch):
    """Which scenes to fetch: seasonal windows over years, cloud limits, a source."""

    model_config = ConfigDict(extra="forbid", frozen=False)


class LakeJobIn(ImageryQueryIn):
    """Fetch -> mask -> graph for an area, as a job."""

    name: str = Field(default="", max_length=200)
    bbox: tuple[float, float, float, float] | None = Field(
        default=None, description="west, south, east, north in degrees"
    )
    area: dict[str, Any] | None = Field(default=None, description="a GeoJSON polygon")
    start: tuple[float, float]
    targets: list[tuple[float, float]] = Field(min_length=1, max_length=12)
    graph: GraphParameters = Field(default_factory=GraphParameters)


class AreaIn(BaseModel):
    """A named area: give its outline as bbox or as a GeoJSON polygon."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field(min_length=1, max_length=200)
    description: str = Field(default="", max_length=5000)
    bbox: tuple[float, float, float, float] | None = Field(
        default=None, description="west, south, east, north in degrees"
    )
    geometry: dict[str, Any] | None = Field(default=None, description="a GeoJSON polygon")


class AreaOut(BaseModel):
    id: int
    name: str
    description: str
    geometry: dict[str, Any]
    bbox: list[float]
    created_at: dt.datetime


class ImageryRunOut(BaseModel):
    id: int
    area_id: int
    job_id: int | None
    query: dict[str, Any]
    overlays: dict[str, Any] = Field(
        description="layer -> {url, bounds (west, south, east, north), title}"
    )
    summary: dict[str, Any]
    created_at: dt.datetime


class SnapIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    points: list[tuple[float, float]] = Field(min_length=1, max_length=100)
    graph: GraphParameters = Field(default_factory=GraphParameters)


class MissionIn(BaseModel):
    """A start and targets in an area, with the options to build the graph and solve."""

    model_config = ConfigDict(extra="forbid")

    area_id: BodyId
    name: str = Field(default="", max_length=200)
    start: tuple[float, float] = Field(description="lon, lat")
    targets: list[tuple[float, float]] = Field(min_length=1, description="lon, lat each")
    graph: GraphParameters = Field(default_factory=GraphParameters)
    solver: SolverParameters = Field(default_factory=SolverParameters)


class MissionOut(BaseModel):
    id: int
    area_id: int
    name: str
    start: list[float]
    targets: list[list[float]]
    graph: dict[str, Any]
    solver: dict[str, Any]
    created_at: dt.datetime
    updated_at: dt.datetime


class MissionPlanIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    imagery_run_id: BodyId | None = Field(
        default=None, description="default: the area's newest run"
    )
    time_limit_s: float | None = Field(
        default=None, gt=0, description="the job is stopped (failed) after this long"
    )


class MissionPlanOut(BaseModel):
    graph_id: int
    instance_id: int
    imagery_run_id: int | None
    job_id: int | None
    policy_id: int | None
    status: str | None
    expected_cost: float | None
    lower_bound: float | None
    created_at: dt.datetime


class GraphOut(BaseModel):
    id: int
    job_id: int | None
    instance_id: int
    imagery_run_id: int | None = None
    mission_id: int | None = None
    bounds: list[float]
    summary: dict[str, Any]
    geojson: dict[str, Any]


class ComparisonJobIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    instance_id: BodyId
    time_limit_s: float | None = Field(default=None, gt=0, description="PCCTP's search budget")
