"""Runs queued jobs: one process per job, watched by a thread of `voyageur serve`.

The watcher renews each job's lease while its process lives, stops the process when the job
is cancelled or over its time limit, and fails the job if the process dies. A job process
writes its own result (guarded by ownership), so a server that is killed mid-job loses only
the lease: the job is requeued when it expires and runs again to completion, once.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import socket
import threading
import time
import traceback
from dataclasses import dataclass, field
from multiprocessing.process import BaseProcess

from sqlalchemy.orm import sessionmaker

from server.db.engine import make_engine
from server.db.models import Job
from server.jobs.handlers import HANDLERS
from server.jobs.queue import JobQueue

__all__ = ["LocalRunner", "execute"]

log = logging.getLogger(__name__)


def execute(url: str, job_id: int, worker: str, attempt: int, lease_s: float) -> None:
    """Run one job to completion in this process and record its outcome."""
    engine = make_engine(url)
    sessions = sessionmaker(engine, expire_on_commit=False)
    queue = JobQueue(sessions, lease_s)
    try:
        with sessions() as session:
            job = session.get(Job, job_id)
            assert job is not None
            handler = HANDLERS[job.kind]
            params = dict(job.params)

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


@dataclass
class _Running:
    job_id: int
    attempt: int
    process: BaseProcess
    started: float
    time_limit_s: float | None


@dataclass
class LocalRunner:
    """A pool of job processes fed from the queue."""

    url: str
    queue: JobQueue
    max_workers: int = 2
    poll_s: float = 0.5
    name: str = field(default_factory=lambda: f"{socket.gethostname()}:{os.getpid()}")

    def __post_init__(self) -> None:
        self._running: dict[int, _Running] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._context = mp.get_context("spawn")

    def start(self) -> None:
        self.queue.requeue_expired()
        self._thread = threading.Thread(target=self._loop, name="voyageur-jobs", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 10.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    def _loop(self) -> None:
        last_sweep = 0.0
        while not self._stop.is_set():
            try:
                if time.monotonic() - last_sweep > self.queue.lease_s / 2:
                    self.queue.requeue_expired()
                    last_sweep = time.monotonic()
                self._watch()
                while len(self._running) < self.max_workers:
                    claimed = self.queue.claim(self.name)
                    if claimed is None:
                        break
                    self._launch(*claimed)
            except Exception:  # keep serving; the database may be briefly unavailable
                log.exception("job loop")
            self._stop.wait(self.poll_s)
        for run in self._running.values():
            run.process.terminate()

    def _launch(self, job_id: int, attempt: int) -> None:
        with self.queue.sessions() as session:
            job = session.get(Job, job_id)
            limit = job.time_limit_s if job is not None else None
        process = self._context.Process(
            target=execute,
            args=(self.url, job_id, self.name, attempt, self.queue.lease_s),
            name=f"voyageur-job-{job_id}",
            daemon=True,
        )
        process.start()
        self._running[job_id] = _Running(job_id, attempt, process, time.monotonic(), limit)

    def _watch(self) -> None:
        for job_id, run in list(self._running.items()):
            if not run.process.is_alive():
                run.process.join()
                if run.process.exitcode:
                    self.queue.finish(
                        job_id,
                        self.name,
                        run.attempt,
                        status="failed",
                        error=f"job process died (exit code {run.process.exitcode})",
                    )
                del self._running[job_id]
                continue
            over = run.time_limit_s is not None and (
                time.monotonic() - run.started > run.time_limit_s
            )
            still_ours = self.queue.heartbeat(job_id, self.name, run.attempt)
            if over or not still_ours:
                run.process.terminate()
                run.process.join(5)
                if over:
                    self.queue.finish(
                        job_id,
                        self.name,
                        run.attempt,
                        status="failed",
                        error=f"time limit of {run.time_limit_s:g} s exceeded",
                    )
                else:
                    self.queue.finish(job_id, self.name, run.attempt, status="cancelled")
                del self._running[job_id]
