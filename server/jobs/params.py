"""Each kind of job's parameters, as one pydantic model: checked when the job is queued and
again when a worker takes it, so a handler reads typed fields, never `params["years"]`.

They are stored as JSON in the job's row (and shown by `GET /v1/jobs/{id}`), flat, with the
field names below.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import ConfigDict, Field, StrictInt, ValidationError

from server.imagery.stac import SceneQuery, seasonal_windows
from server.studies import StudySpec
from shared.inputs import LonLat, StrictInput

__all__ = [
    "PARAMS",
    "CompareParams",
    "ImageryParams",
    "JobParams",
    "LakeParams",
    "LakeStudyParams",
    "MissionParams",
    "PlanParams",
    "SceneSearch",
    "StudyParams",
    "job_params",
    "kind_of",
]


class JobParams(StrictInput):
    """What every job's parameters are: closed (an unknown field is an error) and frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class SceneSearch(JobParams):
    """Which scenes to fetch: seasonal windows over years, cloud limits, a source."""

    years: list[StrictInt] = Field(
        default_factory=lambda: [2018, 2019, 2020, 2021, 2022], min_length=1, max_length=30
    )
    month: int = Field(strict=True, default=6, ge=1, le=12)
    day: int = Field(strict=True, default=1, ge=1, le=28)
    days: int = Field(strict=True, default=30, ge=1, le=366)
    max_cloud_cover: float = Field(default=30.0, ge=0, le=100)
    min_valid_fraction: float = Field(default=0.5, ge=0, le=1)
    catalog: str | None = Field(
        default=None, description="a static STAC catalogue on the server, under an allowed root"
    )
    stac_url: str | None = Field(default=None, max_length=500)

    def scene_query(self, area: Any) -> SceneQuery:
        """The search over `area` (a bbox or a GeoJSON geometry)."""
        return SceneQuery(
            aoi=area,
            windows=seasonal_windows(self.years, self.month, self.day, self.days),
            max_cloud_cover=self.max_cloud_cover,
        )


class PlanParams(JobParams):
    instance_id: StrictInt
    parameters: dict[str, Any] = Field(default_factory=dict)  # SolverParameters, as given


class CompareParams(JobParams):
    instance_id: StrictInt
    time_limit_s: float | None = None


class StudyParams(JobParams):
    suite: StudySpec = Field(default_factory=StudySpec)
    processes: StrictInt = 2
    time_limit_s: float | None = None


class LakeStudyParams(JobParams):
    lake_study_id: StrictInt
    processes: StrictInt = 2
    dask_scheduler: str | None = None  # the server's cluster, when it has one


class ImageryParams(SceneSearch):
    area_id: StrictInt
    area: Any  # the area's GeoJSON geometry
    folder: Path  # where the run's rasters and overlays go


class LakeParams(SceneSearch):
    name: str = ""
    area: Any  # a bbox (west, south, east, north) or a GeoJSON polygon
    start: LonLat
    targets: list[LonLat]
    graph: dict[str, Any] = Field(default_factory=dict)  # GraphParameters, as given
    folder: Path


class MissionParams(JobParams):
    mission_id: StrictInt
    imagery_run_id: StrictInt
    prior_strength: float | None = Field(
        default=None, gt=0, description="learn from earlier missions with this prior; None: do not"
    )
    passage_match_m: float = Field(default=30.0, gt=0)


PARAMS: dict[str, type[JobParams]] = {
    "plan": PlanParams,
    "compare": CompareParams,
    "study": StudyParams,
    "lake_study": LakeStudyParams,
    "imagery": ImageryParams,
    "lake": LakeParams,
    "mission": MissionParams,
}


def kind_of(params: JobParams) -> str:
    """The kind of job these parameters are for."""
    for kind, model in PARAMS.items():
        if type(params) is model:
            return kind
    raise TypeError(f"{type(params).__name__} is not the parameters of a kind of job")


def job_params(kind: str, stored: dict[str, Any]) -> JobParams:
    """A stored job's parameters, checked against its kind's model; `ValueError` names the
    kind and what does not fit."""
    model = PARAMS.get(kind)
    if model is None:
        raise ValueError(f"no such kind of job: {kind!r}; the kinds are {', '.join(PARAMS)}")
    try:
        return model.model_validate(stored)
    except ValidationError as exc:
        raise ValueError(f"the parameters of this {kind} job do not fit its kind: {exc}") from None
