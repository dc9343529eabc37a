"""Batch studies: submit, read the summary, download the table and the plot."""

import tempfile
from pathlib import Path

from fastapi import APIRouter, HTTPException
from fastapi.responses import PlainTextResponse, Response
from sqlalchemy.orm import Session

from server.api.checks import ERROR_RESPONSES, CheckedRoute
from server.api.deps import Planner, QueueDep, RowId, SessionDep, SettingsDep, Viewer, unprocessable
from server.api.jobs import enqueued
from server.api.limits import at_most
from server.api.schemas import JobOut, StudyIn, StudyOut
from server.db.models import Study
from server.jobs.params import StudyParams
from server.studies import regret_csv, regret_plot

__all__ = ["router"]

router = APIRouter(prefix="/v1", route_class=CheckedRoute, responses=ERROR_RESPONSES)


@router.post("/studies", status_code=202, response_model=JobOut)
def create_study(
    body: StudyIn, session: SessionDep, q: QueueDep, settings: SettingsDep, _: Planner
) -> JobOut:
    suite = body.suite
    size = (
        suite.per_cell
        * (suite.max_edges - suite.min_edges + 1)
        * (suite.max_targets - suite.min_targets + 1)
    )
    if size > settings.max_study_instances:
        raise unprocessable(
            "suite", f"{size} instances; the limit is {settings.max_study_instances}"
        )
    if size <= 0:
        raise unprocessable("suite", "the suite is empty: check the min/max ranges")
    at_most(body.processes, settings, "max_job_processes", "processes")
    at_most(body.time_limit_s, settings, "max_instance_seconds", "time_limit_s")
    job_id = q.enqueue(StudyParams(**body.model_dump(exclude_none=True)), session=session)
    return enqueued(session, job_id)


def _study(session: Session, study_id: int) -> Study:
    study = session.get(Study, study_id)
    if study is None:
        raise HTTPException(404, f"study {study_id} does not exist")
    return study


@router.get("/studies/{study_id}", response_model=StudyOut)
def get_study(study_id: RowId, session: SessionDep, _: Viewer) -> StudyOut:
    study = _study(session, study_id)
    return StudyOut(id=study.id, job_id=study.job_id, spec=study.spec, summary=study.summary)


@router.get("/studies/{study_id}/regret.csv", response_class=PlainTextResponse)
def get_study_csv(study_id: RowId, session: SessionDep, _: Viewer) -> PlainTextResponse:
    return PlainTextResponse(regret_csv(_study(session, study_id).rows), media_type="text/csv")


@router.get("/studies/{study_id}/regret.png", response_class=Response)
def get_study_png(study_id: RowId, session: SessionDep, _: Viewer) -> Response:
    rows = _study(session, study_id).rows
    with tempfile.TemporaryDirectory() as tmp:
        picture = regret_plot(rows, Path(tmp) / "regret.png").read_bytes()
    return Response(picture, media_type="image/png")
