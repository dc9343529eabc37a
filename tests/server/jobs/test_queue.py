"""The database job queue: atomic claims, owned completion, requeue after a worker dies."""

from __future__ import annotations

import time

import pytest
from sqlalchemy import select
from sqlalchemy.orm import sessionmaker

from server.db.engine import make_engine, migrate
from server.db.models import Job
from server.jobs.queue import JobQueue
from tests.fixtures.databases import database_url  # noqa: F401  (fixture)


@pytest.fixture
def queue(database_url):  # noqa: F811
    migrate(database_url)
    engine = make_engine(database_url)
    sessions = sessionmaker(engine, expire_on_commit=False)
    with sessions() as s:
        s.query(Job).delete()
        s.commit()
    yield JobQueue(sessions, lease_s=0.5)
    engine.dispose()


def test_each_job_is_claimed_once(queue):
    ids = [queue.enqueue("plan", {"n": i}) for i in range(3)]
    claims = [queue.claim(f"w{i}") for i in range(4)]
    assert [c[0] for c in claims if c] == ids  # oldest first, each once
    assert claims[3] is None


def test_only_the_owner_of_the_current_attempt_can_finish(queue):
    job = queue.enqueue("plan", {})
    claimed = queue.claim("first")
    assert claimed == (job, 1)
    time.sleep(0.7)  # the first worker stops renewing its lease
    assert queue.requeue_expired() == [job]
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
    job = queue.enqueue("plan", {})
    _, attempt = queue.claim("w")

    def store(session):
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        queue.finish(job, "w", attempt, status="succeeded", also=store)
    with queue.sessions() as s:
        assert s.get(Job, job).status == "running"  # nothing half-written


def test_cancel_queued_and_running(queue):
    queued = queue.enqueue("plan", {})
    assert queue.cancel(queued) == "cancelled"
    running = queue.enqueue("plan", {})
    _, attempt = queue.claim("w")
    assert queue.cancel(running) == "running"
    assert queue.heartbeat(running, "w", attempt) is False  # the runner stops it
    assert queue.cancel(10_000) is None
