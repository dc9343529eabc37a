"""The job queue lives in the database, so that nothing queued is lost when the server dies.

- `claim` takes the oldest queued job atomically (one UPDATE ... WHERE status = 'queued') and
  gives it a lease; `heartbeat` extends the lease and reports progress.
- `finish` writes the result together with the status, but only if the caller still owns the
  job (same worker, same attempt, still running): a worker that was presumed dead and whose
  job was handed to another cannot complete it a second time.
- `requeue_expired` puts back jobs whose lease ran out (their worker died: kill -9, power cut).
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable
from typing import Any

from sqlalchemy import event, select, update
from sqlalchemy.orm import Session, sessionmaker

from server.db.engine import session_scope
from server.db.models import Job, JobLog, utcnow
from server.jobs.params import JobParams, kind_of

__all__ = ["TERMINAL", "JobQueue"]

TERMINAL = frozenset({"succeeded", "failed", "cancelled"})


def _owned(job_id: int, worker: str, attempt: int) -> tuple[Any, ...]:
    """The job is still running under this worker and this attempt."""
    return (
        Job.id == job_id,
        Job.worker == worker,
        Job.attempts == attempt,
        Job.status == "running",
    )


class JobQueue:
    def __init__(
        self,
        sessions: sessionmaker[Session],
        lease_s: float = 20.0,
        max_time_limit_s: float | None = None,
    ) -> None:
        self.sessions = sessions
        self.lease_s = lease_s
        self.max_time_limit_s = max_time_limit_s
        self._listeners: list[Callable[[], None]] = []

    def on_enqueue(self, listener: Callable[[], None]) -> None:
        """Call `listener` once a job queued through this queue is committed (a runner in
        the same process starts it then, not at its next poll)."""
        self._listeners.append(listener)

    def _queued(self, *_: Any) -> None:
        for listener in self._listeners:
            listener()

    def enqueue(
        self,
        params: JobParams,
        *,
        time_limit_s: float | None = None,
        session: Session | None = None,
    ) -> int:
        """Queue a job of the kind its parameters' model names; its id."""
        kind = kind_of(params)
        if self.max_time_limit_s is not None:  # no job runs unbounded
            time_limit_s = min(time_limit_s or self.max_time_limit_s, self.max_time_limit_s)
        job = Job(
            kind=kind,
            params=params.model_dump(mode="json"),
            time_limit_s=time_limit_s,
            status="queued",
            progress=0.0,
            message="queued",
            attempts=0,
            cancel_requested=False,
        )
        if session is not None:
            session.add(job)
            session.flush()
            if self._listeners:
                event.listen(session, "after_commit", self._queued, once=True)
            return job.id
        with session_scope(self.sessions) as s:
            s.add(job)
            s.flush()
            job_id = job.id
        self._queued()
        return job_id

    def claim(self, worker: str) -> tuple[int, int] | None:
        """The oldest queued job, now running under `worker`: (job id, attempt)."""
        with session_scope(self.sessions) as s:
            for _ in range(5):
                candidate = s.scalar(
                    select(Job.id).where(Job.status == "queued").order_by(Job.id).limit(1)
                )
                if candidate is None:
                    return None
                now = utcnow()
                taken = s.execute(
                    update(Job)
                    .where(Job.id == candidate, Job.status == "queued")
                    .values(
                        status="running",
                        worker=worker,
                        attempts=Job.attempts + 1,
                        lease_until=now + dt.timedelta(seconds=self.lease_s),
                        started_at=now,
                        message="started",
                    )
                    .returning(Job.attempts)
                ).scalar()
                if taken is not None:
                    s.add(JobLog(job_id=candidate, message=f"attempt {taken} on {worker}"))
                    return candidate, int(taken)
            return None

    def heartbeat(
        self,
        job_id: int,
        worker: str,
        attempt: int,
        progress: float | None = None,
        message: str | None = None,
    ) -> bool:
        """Extend the lease (and record progress); False when the job is no longer ours or
        cancellation was asked for."""
        values: dict[str, Any] = {"lease_until": utcnow() + dt.timedelta(seconds=self.lease_s)}
        if progress is not None:
            values["progress"] = max(0.0, min(1.0, progress))
        if message is not None:
            values["message"] = message[:2000]
        with session_scope(self.sessions) as s:
            owned = s.execute(
                update(Job)
                .where(*_owned(job_id, worker, attempt))
                .values(**values)
                .returning(Job.cancel_requested)
            ).scalar()
        return owned is not None and not owned

    def finish(
        self,
        job_id: int,
        worker: str,
        attempt: int,
        *,
        status: str,
        result: dict[str, Any] | None = None,
        error: str | None = None,
        also: Callable[[Session], dict[str, Any]] | None = None,
    ) -> bool:
        """Complete a job we own. `also` writes the job's products in the same transaction and
        returns the result to store, so products and status are committed together or not."""
        assert status in TERMINAL
        with session_scope(self.sessions) as s:
            done = s.execute(
                update(Job)
                .where(*_owned(job_id, worker, attempt))
                .values(
                    status=status,
                    result=result,
                    error=error,
                    finished_at=utcnow(),
                    progress=1.0 if status == "succeeded" else Job.progress,
                    message=status if error is None else error[:2000],
                    lease_until=None,
                )
                .returning(Job.id)
            ).scalar()
            if done is None:
                s.rollback()
                return False
            if also is not None:
                stored = also(s)
                s.execute(update(Job).where(Job.id == job_id).values(result=stored))
            s.add(JobLog(job_id=job_id, message=f"{status} (attempt {attempt})"))
            return True

    def cancel(self, job_id: int) -> str | None:
        """Cancel a queued job now, or ask a running one to stop; returns the new status."""
        with session_scope(self.sessions) as s:
            job = s.get(Job, job_id)
            if job is None:
                return None
            if job.status == "queued":
                job.status, job.finished_at, job.message = "cancelled", utcnow(), "cancelled"
            elif job.status == "running":
                job.cancel_requested = True
            return job.status

    def owns(self, job_id: int, worker: str, attempt: int) -> bool:
        """Whether the job still runs as this attempt, uncancelled (nothing written)."""
        with session_scope(self.sessions) as s:
            found = s.execute(
                select(Job.cancel_requested).where(*_owned(job_id, worker, attempt))
            ).scalar()
        return found is not None and not found

    def release(self, job_id: int, worker: str, attempt: int, why: str) -> bool:
        """Put a job we own back in the queue now (a shutdown interrupted it)."""
        with session_scope(self.sessions) as s:
            released = s.execute(
                update(Job)
                .where(*_owned(job_id, worker, attempt))
                .values(status="queued", worker=None, message=f"requeued: {why}")
                .returning(Job.id)
            ).scalar()
            if released is not None:
                s.add(JobLog(job_id=job_id, message=f"requeued: {why}"))
        return released is not None

    def requeue_expired(self, now: dt.datetime | None = None) -> list[int]:
        """Jobs whose worker stopped renewing its lease go back to the queue; `now` (default
        the clock's) is the moment the leases are judged at."""
        with session_scope(self.sessions) as s:
            ids = list(
                s.scalars(
                    update(Job)
                    .where(Job.status == "running", Job.lease_until < (now or utcnow()))
                    .values(status="queued", worker=None, message="requeued: its worker stopped")
                    .returning(Job.id)
                )
            )
            for job_id in ids:
                s.add(JobLog(job_id=job_id, message="lease expired; requeued"))
            return ids
