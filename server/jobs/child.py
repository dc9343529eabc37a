"""`python -m server.jobs.child JOB_ID WORKER ATTEMPT LEASE_S PARENT_PID`: one job, then exit.

The database URL comes in the environment (`VOYAGEUR_JOB_DATABASE_URL`), not the command
line, where `ps` would show its password.

`python -m server.jobs.child --spare PARENT_PID` is the same process started ahead of its job:
it does its imports (about 2 s of a job's start), then waits for one line of JSON on stdin
naming the job (`url`, `job_id`, `worker`, `attempt`, `lease_s`) and runs it. The runner keeps
one such spare ready, so a click on *Plan* does not wait for Python's imports.
It is still one fresh process per job: nothing a job leaves in memory reaches the next.
"""

from __future__ import annotations

import importlib
import json
import logging
import os
import sys
import traceback

from server.lifetime import die_with_parent

__all__ = ["ENV_URL", "execute", "main"]

ENV_URL = "VOYAGEUR_JOB_DATABASE_URL"
WARM = ("server.jobs.handlers", "server.jobs.params", "server.jobs.queue", "server.db.engine")
"""What a spare imports ahead: every handler and what a plan needs (NumPy, SciPy,
scikit-image, rasterio, Shapely, SQLAlchemy, the solver). scikit-learn and Matplotlib load in
the jobs that use them (imagery, studies)."""
log = logging.getLogger(__name__)


def main(argv: list[str]) -> int:
    if argv[:1] == ["--spare"]:
        return spare(int(argv[1]))
    job_id, worker, attempt, lease_s, parent = argv
    die_with_parent(int(parent))  # first: before the imports that take a while
    execute(os.environ[ENV_URL], int(job_id), worker, int(attempt), float(lease_s))
    return 0


def spare(parent: int) -> int:
    """Import what jobs use, then run the job named on stdin; nothing if stdin just closes."""
    die_with_parent(parent)
    for module in WARM:  # the slow imports, done before a job waits for them
        importlib.import_module(module)

    line = sys.stdin.readline()
    if not line.strip():
        return 0  # the runner stopped, or replaced this spare
    order = json.loads(line)
    execute(
        order["url"],
        int(order["job_id"]),
        str(order["worker"]),
        int(order["attempt"]),
        float(order["lease_s"]),
    )
    return 0


def execute(url: str, job_id: int, worker: str, attempt: int, lease_s: float) -> None:
    """Run one job to completion in this process and record its outcome."""
    from sqlalchemy.orm import sessionmaker

    from server.db.engine import make_engine
    from server.db.models import Job
    from server.jobs.handlers import HANDLERS
    from server.jobs.params import job_params
    from server.jobs.queue import JobQueue

    engine = make_engine(url)
    sessions = sessionmaker(engine, expire_on_commit=False)
    queue = JobQueue(sessions, lease_s)
    try:
        with sessions() as session:
            job = session.get(Job, job_id)
            assert job is not None
            handler = HANDLERS[job.kind]
            params = job_params(job.kind, job.params)  # checked again: the row may be old

            def progress(fraction: float, message: str) -> None:
                queue.heartbeat(job_id, worker, attempt, fraction, message)

            store = handler(session, params, progress, job_id)
        queue.finish(job_id, worker, attempt, status="succeeded", also=store)
    except Exception as exc:  # a failed job is a status with its reason, not a crash
        log.warning("job %s failed: %s", job_id, exc)
        queue.finish(
            job_id,
            worker,
            attempt,
            status="failed",
            error=f"{type(exc).__name__}: {exc}",
            result={"traceback": traceback.format_exc(limit=5)},
        )
    finally:
        engine.dispose()


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
