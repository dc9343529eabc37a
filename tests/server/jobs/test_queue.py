"""The database job queue: atomic claims, owned completion, requeue after a worker dies."""

from __future__ import annotations

import datetime as dt

import pytest
from sqlalchemy import select
from sqlalchemy.orm import sessionmaker

from server.db.engine import make_engine, migrate
from server.db.models import Job, utcnow
from server.jobs.child import execute
from server.jobs.params import PlanParams, job_params
from server.jobs.queue import JobQueue

pytestmark = pytest.mark.databases  # what differs between the two: on both


@pytest.fixture
def queue(database_url):
    migrate(database_url)
    engine = make_engine(database_url)
    sessions = sessionmaker(engine, expire_on_commit=False)
    with sessions() as s:
        s.query(Job).delete()
        s.commit()
    yield JobQueue(sessions, lease_s=0.5)
    engine.dispose()


def test_each_job_is_claimed_once(queue):
    ids = [queue.enqueue(PlanParams(instance_id=i)) for i in range(3)]
    claims = [queue.claim(f"w{i}") for i in range(4)]
    assert [c[0] for c in claims if c] == ids  # oldest first, each once
    assert claims[3] is None


def test_only_the_owner_of_the_current_attempt_can_finish(queue):
    job = queue.enqueue(PlanParams(instance_id=1))
    claimed = queue.claim("first")
    assert claimed == (job, 1)
    assert queue.requeue_expired() == []  # its lease holds
    # The first worker stops renewing its lease: judged a second later, it has expired.
    assert queue.requeue_expired(utcnow() + dt.timedelta(seconds=1)) == [job]
    assert queue.claim("second") == (job, 2)
    # The presumed-dead first worker comes back: it can neither renew nor complete.
    assert not queue.heartbeat(job, "first", 1)
    assert not queue.finish(job, "first", 1, status="succeeded", result={"who": "first"})
    assert queue.finish(job, "second", 2, status="succeeded", result={"who": "second"})
    with queue.sessions() as s:
        row = s.scalar(select(Job).where(Job.id == job))
        assert row is not None and row.status == "succeeded" and row.result == {"who": "second"}
        assert row.attempts == 2


def test_products_and_status_commit_together(queue):
    job = queue.enqueue(PlanParams(instance_id=1))
    _, attempt = queue.claim("w")

    def store(session):
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        queue.finish(job, "w", attempt, status="succeeded", also=store)
    with queue.sessions() as s:
        assert s.get(Job, job).status == "running"  # nothing half-written


def test_cancel_queued_and_running(queue):
    queued = queue.enqueue(PlanParams(instance_id=1))
    assert queue.cancel(queued) == "cancelled"
    running = queue.enqueue(PlanParams(instance_id=1))
    _, attempt = queue.claim("w")
    assert queue.cancel(running) == "running"
    assert queue.heartbeat(running, "w", attempt) is False  # the runner stops it
    assert queue.cancel(10_000) is None


def test_a_job_is_queued_with_its_kinds_parameters_and_checked_again_when_run(queue, database_url):
    job = queue.enqueue(PlanParams(instance_id=7, parameters={"time_limit_s": 5}))
    with queue.sessions() as s:
        row = s.get(Job, job)
        assert row.kind == "plan"
        assert row.params == {"instance_id": 7, "parameters": {"time_limit_s": 5}}
    with pytest.raises(ValueError, match=r"this plan job do not fit its kind(.|\n)*instance_id"):
        job_params("plan", {"instance_id": "seven"})
    with pytest.raises(ValueError, match="no such kind of job: 'paint'"):
        job_params("paint", {})
    # A row written by an older server, whose parameters no longer fit: the job fails with
    # the reason, it does not crash the worker.
    with queue.sessions() as s:
        s.get(Job, job).params = {"instance": 7}
        s.commit()
    _, attempt = queue.claim("w")
    execute(database_url, job, "w", attempt, lease_s=5)
    with queue.sessions() as s:
        row = s.get(Job, job)
        assert row.status == "failed" and "do not fit its kind" in row.error
        assert "instance_id" in row.error
