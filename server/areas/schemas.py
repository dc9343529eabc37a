"""Request and response bodies of areas, their imagery runs and missions."""

from __future__ import annotations

import datetime as dt
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from server.api.schemas import BodyId
from server.graph.build import GraphParameters
from shared.inputs import LonLat, StrictInput
from shared.planning.solve import SolverParameters

__all__ = [
    "AreaIn",
    "AreaOut",
    "ImageryRunOut",
    "MissionIn",
    "MissionOut",
    "MissionPlanIn",
    "MissionPlanOut",
    "SnapIn",
]


class AreaIn(StrictInput):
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


class SnapIn(StrictInput):
    model_config = ConfigDict(extra="forbid")

    points: list[LonLat] = Field(min_length=1, max_length=100)
    graph: GraphParameters = Field(default_factory=GraphParameters)


class MissionIn(StrictInput):
    """A start and targets in an area, with the options to build the graph and solve."""

    model_config = ConfigDict(extra="forbid")

    area_id: BodyId
    name: str = Field(default="", max_length=200)
    start: LonLat = Field(description="lon, lat")
    targets: list[LonLat] = Field(min_length=1, description="lon, lat each")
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


class MissionPlanIn(StrictInput):
    model_config = ConfigDict(extra="forbid")

    imagery_run_id: BodyId | None = Field(
        default=None, description="default: the area's newest run"
    )
    time_limit_s: float | None = Field(
        default=None, gt=0, description="the job is stopped (failed) after this long"
    )
    learn: bool = Field(
        default=True,
        description="plan with what earlier missions found of the passages (Beta posteriors "
        "seeded by the satellite); false plans with the satellite's estimates alone",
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


class SiteOut(BaseModel):
    lon: float
    lat: float
    value: float = Field(description="the index there (seasonal median)")
    share: float = Field(description="the fraction of the sure water its cluster stands for")


class SitesOut(BaseModel):
    index: str
    title: str
    percentiles: dict[str, float] = Field(description="p5, p50, p95 of the index over the water")
    sites: list[SiteOut]
