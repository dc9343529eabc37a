"""Request and response bodies the API shares (ids, jobs) and those of planning; each domain
package keeps its own beside its routes (`server.areas.schemas`, `server.live.schemas`)."""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from server.graph.build import GraphParameters
from server.jobs.params import SceneSearch
from server.studies import StudySpec
from shared.inputs import LonLat, StrictInput
from shared.planning.solve import SolverParameters

__all__ = [
    "BodyId",
    "ComparisonJobIn",
    "GraphOut",
    "ImageryQueryIn",
    "InstanceOut",
    "JobOut",
    "LakeJobIn",
    "PlanJobIn",
    "PolicyOut",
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


class PlanJobIn(StrictInput):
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


class StudyIn(StrictInput):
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
    start: LonLat
    targets: list[LonLat] = Field(min_length=1, max_length=12)
    graph: GraphParameters = Field(default_factory=GraphParameters)


class GraphOut(BaseModel):
    id: int
    job_id: int | None
    instance_id: int
    imagery_run_id: int | None = None
    mission_id: int | None = None
    bounds: list[float]
    summary: dict[str, Any]
    geojson: dict[str, Any]


class ComparisonJobIn(StrictInput):
    model_config = ConfigDict(extra="forbid")

    instance_id: BodyId
    time_limit_s: float | None = Field(default=None, gt=0, description="PCCTP's search budget")


class PassageObservationOut(BaseModel):
    outcome: str = Field(description="traversable or blocked")
    observed_at: dt.datetime
    season: str
    execution_id: int | None
    edge: str = Field(description="the passage as that execution's instance names it")
    instance_id: int


class PassageOut(BaseModel):
    """One uncertain passage of an instance: what the satellite said, what the boats found,
    and the probability learnt from both."""

    u: int | str
    v: int | str
    kind: str | None = Field(
        default=None, description="pinch (a narrow passage) or windy (open water in wind)"
    )
    middle: list[float] | None = Field(description="lon, lat of the middle of its waterway")
    p_block_satellite: float
    p_block_planned: float = Field(description="what this instance's plans used")
    p_block_now: float = Field(description="the posterior mean with every observation so far")
    interval_90: list[float] = Field(description="90 % credible interval of p_block_now")
    blocked: int
    open: int
    history: list[float] = Field(
        description="the posterior mean before any observation, then after each, oldest first"
    )
    observations: list[PassageObservationOut]
    prior_strength: float
