"""Lake studies over HTTP (`server.lake_studies`): submit one, follow it lake by lake, download
its table and figure, and the lakes as GeoJSON for the map."""

from __future__ import annotations

import datetime as dt
import tempfile
import uuid
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query
from fastapi.responses import PlainTextResponse, Response
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server.api.checks import ERROR_RESPONSES, CheckedRoute
from server.api.deps import Planner, QueueDep, RowId, SessionDep, SettingsDep, Viewer, unprocessable
from server.api.jobs import job_out
from server.api.limits import at_most
from server.api.schemas import JobOut
from server.db.models import Job, LakeStudy, LakeStudyLake
from server.jobs.params import LakeStudyParams
from server.lake_studies.outlines import OutlineError, select_lakes
from server.lake_studies.results import (
    lake_gain_m,
    lakes_geojson,
    study_csv,
    study_figure,
    study_parquet,
    study_rows,
    study_summary,
)
from server.lake_studies.spec import LakeStudySpec
from server.lake_studies.store import read_lakes

__all__ = ["router"]

router = APIRouter(prefix="/v1", route_class=CheckedRoute, responses=ERROR_RESPONSES)


class LakeStudyIn(LakeStudySpec):
    """A lake study, and the local processes its job may use (ignored on a Dask cluster)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    processes: int = Field(default=2, ge=1, le=64)


class CsvResponse(PlainTextResponse):
    media_type = "text/csv"


class ParquetResponse(Response):
    media_type = "application/vnd.apache.parquet"


class PngResponse(Response):
    media_type = "image/png"


class LakeOut(BaseModel):
    index: int
    name: str
    status: str
    reason: str | None = None
    gain_m: float | None = Field(
        None, description="how much less PCCTP sails than the best baseline, mean over sets"
    )
    bbox: list[float]
    sets: list[dict[str, Any]]


class LakeStudyBrief(BaseModel):
    id: int
    created_at: dt.datetime
    lakes: str = Field(description="the outline set: a bundled set's name, or N features")
    lakes_total: int
    lakes_finished: int
    status: str | None = Field(description="its job's status")
    progress: float | None = None


class LakeStudyOut(BaseModel):
    id: int
    job: JobOut | None
    spec: dict[str, Any]
    lakes_total: int
    lakes_finished: int
    summary: dict[str, Any] = Field(
        description="the Fig. 8 table over the lakes finished so far (final once the job ends)"
    )
    lakes: list[LakeOut]


@router.post("/lake-studies", status_code=202, response_model=LakeStudyOut)
def create_lake_study(
    body: LakeStudyIn, session: SessionDep, q: QueueDep, settings: SettingsDep, _: Planner
) -> LakeStudyOut:
    at_most(body.processes, settings, "max_job_processes", "processes")
    at_most(body.time_limit_s, settings, "max_instance_seconds", "time_limit_s")
    if body.imagery.source == "stac":
        allowed = [u.rstrip("/") for u in settings.stac_urls]
        if not allowed:
            raise unprocessable(
                "imagery.stac_url",
                "this server searches no STAC API (VOYAGEUR_STAC_URLS is empty); use the "
                "synthetic source, or an admin adds a STAC API to VOYAGEUR_STAC_URLS",
            )
        if (body.imagery.stac_url or allowed[0]).rstrip("/") not in allowed:
            raise unprocessable(
                "imagery.stac_url",
                "this server searches only " + ", ".join(allowed) + "; an admin adds others "
                "to VOYAGEUR_STAC_URLS",
            )
    spec = LakeStudySpec.model_validate(body.model_dump(exclude={"processes"}))
    try:
        lakes = select_lakes(spec)
    except OutlineError as exc:
        raise unprocessable("lakes", str(exc).removeprefix("lakes: ")) from None
    if len(lakes) > settings.max_study_lakes:
        raise unprocessable(
            "lakes",
            f"{len(lakes)} lakes pass the filter; this server's ceiling is "
            f"{settings.max_study_lakes} (VOYAGEUR_MAX_STUDY_LAKES): set max_lakes",
        )
    folder = settings.resolved_data_dir / "lake-studies" / uuid.uuid4().hex
    study = LakeStudy(spec=spec.model_dump(mode="json"), lakes_total=len(lakes), folder=str(folder))
    session.add(study)
    session.flush()
    study.job_id = q.enqueue(
        LakeStudyParams(
            lake_study_id=study.id,
            processes=body.processes,
            dask_scheduler=settings.dask_scheduler,
        ),
        session=session,
    )
    session.commit()
    return _out(session, study)


@router.get("/lake-studies", response_model=list[LakeStudyBrief])
def list_lake_studies(
    session: SessionDep, _: Viewer, limit: Annotated[int, Query(ge=1, le=500)] = 50
) -> list[LakeStudyBrief]:
    """The newest lake studies first, each with how far its job has got."""
    finished = dict(
        session.execute(
            select(LakeStudyLake.study_id, func.count()).group_by(LakeStudyLake.study_id)
        ).all()
    )
    studies = session.scalars(select(LakeStudy).order_by(LakeStudy.id.desc()).limit(limit))
    out = []
    for study in studies:
        job = session.get(Job, study.job_id) if study.job_id is not None else None
        out.append(
            LakeStudyBrief(
                id=study.id,
                created_at=study.created_at,
                lakes=_lakes_label(study.spec),
                lakes_total=study.lakes_total,
                lakes_finished=finished.get(study.id, 0),
                status=job.status if job is not None else None,
                progress=job.progress if job is not None else None,
            )
        )
    return out


def _lakes_label(spec: dict[str, Any]) -> str:
    lakes = spec.get("lakes")
    if isinstance(lakes, dict):  # the caller's own outlines: not echoed back
        return f"{len(lakes.get('features', []))} features"
    return str(lakes)


def _study(session: Session, study_id: int) -> LakeStudy:
    study = session.get(LakeStudy, study_id)
    if study is None:
        raise HTTPException(404, f"lake study {study_id} does not exist")
    return study


def _out(session: Session, study: LakeStudy) -> LakeStudyOut:
    lakes = read_lakes(session, study.id)
    job = session.get(Job, study.job_id) if study.job_id is not None else None
    spec = {**study.spec, "lakes": _lakes_label(study.spec)}
    return LakeStudyOut(
        id=study.id,
        job=job_out(job) if job is not None else None,
        spec=spec,
        lakes_total=study.lakes_total,
        lakes_finished=len(lakes),
        summary=study.summary or study_summary(lakes, study.lakes_total),
        lakes=[
            LakeOut(
                index=lake["index"],
                name=lake["name"],
                status=lake["status"],
                reason=lake.get("reason"),
                gain_m=lake_gain_m(lake),
                bbox=lake.get("water_bounds") or lake.get("bbox") or [],
                sets=lake["sets"],
            )
            for lake in lakes
        ],
    )


def _rows(session: Session, study_id: int) -> list[dict[str, Any]]:
    return study_rows(read_lakes(session, _study(session, study_id).id))


# The file routes come first: `{study_id}` alone would take "7.csv" for an id.
@router.get("/lake-studies/{study_id}.csv", response_class=CsvResponse)
def get_lake_study_csv(study_id: RowId, session: SessionDep, _: Viewer) -> CsvResponse:
    """One row per solved target set; costs and regrets in metres."""
    return CsvResponse(study_csv(_rows(session, study_id)))


@router.get("/lake-studies/{study_id}.parquet", response_class=ParquetResponse)
def get_lake_study_parquet(study_id: RowId, session: SessionDep, _: Viewer) -> Response:
    rows = _rows(session, study_id)
    with tempfile.TemporaryDirectory() as tmp:
        data = study_parquet(rows, Path(tmp) / "study.parquet").read_bytes()
    return ParquetResponse(data)


@router.get("/lake-studies/{study_id}.png", response_class=PngResponse)
def get_lake_study_png(study_id: RowId, session: SessionDep, _: Viewer) -> Response:
    """The seed paper's Fig. 8: regret by number of targets, PCCTP's solve times."""
    rows = _rows(session, study_id)
    if not rows:
        raise HTTPException(404, f"lake study {study_id} has no solved target set yet")
    with tempfile.TemporaryDirectory() as tmp:
        title = f"lake study {study_id}: {len(rows)} target sets"
        data = study_figure(rows, Path(tmp) / "study.png", title).read_bytes()
    return PngResponse(data)


@router.get("/lake-studies/{study_id}/lakes.geojson")
def get_lake_study_lakes(study_id: RowId, session: SessionDep, _: Viewer) -> dict[str, Any]:
    """The finished lakes' outlines with their status and regret gain (m), for the map."""
    return lakes_geojson(read_lakes(session, _study(session, study_id).id))


@router.get("/lake-studies/{study_id}", response_model=LakeStudyOut)
def get_lake_study(study_id: RowId, session: SessionDep, _: Viewer) -> LakeStudyOut:
    return _out(session, _study(session, study_id))
