"""Jobs over HTTP, whatever their kind: list, read, logs, cancel; and a job as a caller may
see it (admins get tracebacks and server paths, others one line)."""

import re
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.api.checks import ERROR_RESPONSES, CheckedRoute
from server.api.deps import (
    Caller,
    Planner,
    QueueDep,
    RowId,
    SessionDep,
    Viewer,
)
from server.api.schemas import JobOut
from server.api.security import role_allows
from server.db.models import Job, JobLog

__all__ = ["enqueued", "job_out", "public_error", "router"]

router = APIRouter(prefix="/v1", route_class=CheckedRoute, responses=ERROR_RESPONSES)

# An absolute POSIX path (not the path part of a URL): /srv/voyageur/areas/a-1/catalog.json
_PATH = re.compile(r"(?<![\w.:/])/(?:[^\s/:'\"]+/)+([^\s/:'\",;)]+)")
# What a job records for its operators only: where its files are, how it failed inside.
_ADMIN_PARAMS = ("folder",)


def public_error(text: str) -> str:
    """An error as anyone but an admin sees it: its first line, server paths cut to names."""
    first = (text.strip().splitlines() or [""])[0]
    return _PATH.sub(r"\1", first)[:500]


def _sees_all(who: Caller | None) -> bool:
    return who is not None and role_allows(who.role, "admin")


def job_out(job: Job, who: Caller | None = None) -> JobOut:
    """A job as the caller may see it: admins get the traceback and server paths."""
    out = JobOut.model_validate(job, from_attributes=True)
    if _sees_all(who):
        return out
    result = out.result
    if result is not None and "traceback" in result:
        result = {k: v for k, v in result.items() if k != "traceback"}
    return out.model_copy(
        update={
            "params": {k: v for k, v in out.params.items() if k not in _ADMIN_PARAMS},
            "result": result,
            "error": None if out.error is None else public_error(out.error),
            "message": public_error(out.message),
        }
    )


def enqueued(session: Session, job_id: int) -> JobOut:
    """The job just queued in this request's session."""
    job = session.get(Job, job_id)
    assert job is not None
    return job_out(job)


@router.get("/jobs", response_model=list[JobOut])
def list_jobs(
    session: SessionDep, who: Viewer, limit: Annotated[int, Query(ge=1, le=500)] = 50
) -> list[JobOut]:
    """The newest jobs; errors in one line without server paths unless the caller is admin."""
    jobs = session.scalars(select(Job).order_by(Job.id.desc()).limit(limit))
    return [job_out(j, who) for j in jobs]


@router.get("/jobs/{job_id}", response_model=JobOut)
def get_job(job_id: RowId, session: SessionDep, who: Viewer) -> JobOut:
    job = session.get(Job, job_id)
    if job is None:
        raise HTTPException(404, f"job {job_id} does not exist")
    return job_out(job, who)


@router.get("/jobs/{job_id}/logs")
def get_job_logs(job_id: RowId, session: SessionDep, who: Viewer) -> list[dict[str, str]]:
    """What happened to a job: claims, attempts, requeues, its end."""
    if session.get(Job, job_id) is None:
        raise HTTPException(404, f"job {job_id} does not exist")
    logs = session.scalars(select(JobLog).where(JobLog.job_id == job_id).order_by(JobLog.id))
    admin = _sees_all(who)
    return [
        {"at": log.at.isoformat(), "message": log.message if admin else public_error(log.message)}
        for log in logs
    ]


@router.post("/jobs/{job_id}/cancel", response_model=JobOut)
def cancel_job(job_id: RowId, session: SessionDep, q: QueueDep, who: Planner) -> JobOut:
    if q.cancel(job_id) is None:
        raise HTTPException(404, f"job {job_id} does not exist")
    session.expire_all()
    job = session.get(Job, job_id)
    assert job is not None
    return job_out(job, who)
