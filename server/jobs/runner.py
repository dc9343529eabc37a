"""Runs queued jobs: one process per job, watched by a thread of `voyageur server serve`.

The watcher renews each job's lease while its process lives, stops the process when the job
is cancelled or over its time limit, and fails the job if the process dies. A job process
writes its own result (guarded by ownership), so a server that is killed mid-job loses only
the lease: the job is requeued when it expires and runs again to completion, once.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import socket
import sys
import threading
import time
from dataclasses import dataclass, field
from subprocess import PIPE, Popen
from typing import Any, Protocol

from sqlalchemy.orm import sessionmaker

from server.db.engine import make_engine
from server.db.models import Job
from server.jobs.child import ENV_URL
from server.jobs.queue import JobQueue
from server.lifetime import stop_group

__all__ = [
    "Attempt",
    "DaskLauncher",
    "LocalRunner",
    "ProcessLauncher",
    "execute_isolated",
]

log = logging.getLogger(__name__)


class Execution(Protocol):
    """One job being run somewhere: a local process or a Dask task."""

    def running(self) -> bool: ...

    def failure(self) -> str | None:
        """Why it ended without recording its own outcome, or None."""
        ...

    def stop(self) -> None: ...


@dataclass(frozen=True)
class Attempt:
    """One attempt at a job, as a launcher starts it."""

    url: str
    job_id: int
    worker: str
    attempt: int
    lease_s: float
    time_limit_s: float | None


class Launcher(Protocol):
    def prepare(self) -> None:
        """Get ready for the first job (the runner calls it once, on start)."""
        ...

    def launch(self, attempt: Attempt) -> Execution: ...

    def close(self) -> None: ...


def spawn_job(a: Attempt) -> Popen[bytes]:
    """A fresh interpreter for one job (no state leaks between jobs), leading its own process
    group and dying with its parent (`server.lifetime`)."""
    return Popen(
        [
            sys.executable,
            "-m",
            "server.jobs.child",
            str(a.job_id),
            a.worker,
            str(a.attempt),
            str(a.lease_s),
            str(os.getpid()),
        ],
        env={**os.environ, ENV_URL: a.url},
        start_new_session=True,
    )


class _ProcessExecution:
    def __init__(self, process: Popen[bytes]) -> None:
        self.process = process

    def running(self) -> bool:
        return self.process.poll() is None

    def failure(self) -> str | None:
        code = self.process.wait()
        stop_group(self.process)  # pool workers a crashed job may have left behind
        return f"job process died (exit code {code})" if code else None

    def stop(self) -> None:
        stop_group(self.process)


def spawn_spare() -> Popen[bytes]:
    """A job process started before its job (`server.jobs.child --spare`): it imports, then
    waits for the job on stdin. Like `spawn_job`, it leads its own group and dies with us."""
    return Popen(
        [sys.executable, "-m", "server.jobs.child", "--spare", str(os.getpid())],
        stdin=PIPE,
        start_new_session=True,
    )


def _hand_over(spare: Popen[bytes], a: Attempt) -> bool:
    """Give the job to a waiting spare; False when the spare is gone (it crashed, was
    killed) and the job needs a process of its own."""
    if spare.poll() is not None or spare.stdin is None:
        return False
    order = {
        "url": a.url,
        "job_id": a.job_id,
        "worker": a.worker,
        "attempt": a.attempt,
        "lease_s": a.lease_s,
    }
    try:
        spare.stdin.write(json.dumps(order).encode() + b"\n")
        spare.stdin.close()
    except (BrokenPipeError, ValueError):
        return False
    return True


class ProcessLauncher:
    """Each job in a fresh local process; the runner watches its time limit.

    With `spare` (the default), one process waits with its imports done, takes the next job
    and is replaced at once: a job starts in milliseconds instead of the 2 s of importing
    NumPy, SciPy, scikit-image and rasterio that a cold `python -m` costs on a small machine."""

    def __init__(self, spare: bool = True) -> None:
        self.keep_spare = spare
        self._spare: Popen[bytes] | None = None

    @property
    def waiting_pid(self) -> int | None:
        """The process waiting for the next job, if one is."""
        return self._spare.pid if self._spare is not None else None

    def prepare(self) -> None:
        if self.keep_spare and self._spare is None:
            self._spare = spawn_spare()

    def launch(self, attempt: Attempt) -> Execution:
        spare, self._spare = self._spare, None
        if spare is not None and _hand_over(spare, attempt):
            process = spare
        else:
            if spare is not None:
                stop_group(spare, grace_s=0.5)
            process = spawn_job(attempt)
        self.prepare()
        return _ProcessExecution(process)

    def close(self) -> None:
        spare, self._spare = self._spare, None
        if spare is not None:
            stop_group(spare, grace_s=2.0)


def execute_isolated(a: Attempt, poll_s: float = 0.5) -> None:
    """A job as a Dask task: the work runs in a child process that this task kills when the
    job is cancelled, over its time limit, or no longer this attempt's. A Dask task itself
    cannot be interrupted; this way its worker thread is free again at once. While it waits
    it leaves the worker's thread pool (`secede`), so the tasks its job submits (a lake
    study's lakes) run on that worker too instead of waiting behind it."""
    from distributed import secede

    with contextlib.suppress(ValueError):  # not on a Dask worker: a direct call
        secede()  # type: ignore[no-untyped-call]
    process = spawn_job(a)
    engine = make_engine(a.url)
    queue = JobQueue(sessionmaker(engine), a.lease_s)
    began = time.monotonic()
    over = False
    try:
        while process.poll() is None:
            time.sleep(poll_s)
            over = a.time_limit_s is not None and time.monotonic() - began > a.time_limit_s
            if over or not queue.owns(a.job_id, a.worker, a.attempt):
                break
    finally:
        stop_group(process)
        engine.dispose()
    if over:
        # Stopped here, not dead of its own: say why, whichever side notices first (the
        # runner's watch enforces the same limit).
        raise RuntimeError(f"time limit of {a.time_limit_s:g} s exceeded")
    if process.returncode:
        raise RuntimeError(f"job process died (exit code {process.returncode})")


class _DaskExecution:
    def __init__(self, future: Any) -> None:
        self.future = future

    def running(self) -> bool:
        return not self.future.done()

    def failure(self) -> str | None:
        if self.future.status == "error":
            return f"Dask task failed: {self.future.exception()}"
        if self.future.status == "cancelled":
            return "Dask task was cancelled"
        return None

    def stop(self) -> None:
        # The task ends its job process itself once the job is no longer its attempt's
        # (`execute_isolated`); cancelling the future frees a task not yet started.
        self.future.cancel()


class DaskLauncher:
    """Jobs as tasks on a Dask distributed cluster (`--dask-scheduler tcp://HOST:PORT`)."""

    def __init__(self, address: str) -> None:
        from distributed import Client

        try:
            self.client = Client(address, timeout=10)  # type: ignore[no-untyped-call]
        except OSError as exc:
            raise RuntimeError(f"cannot reach the Dask scheduler at {address} ({exc})") from None

    def launch(self, attempt: Attempt) -> Execution:
        future = self.client.submit(
            execute_isolated,
            attempt,
            key=f"voyageur-job-{attempt.job_id}-{attempt.attempt}",
            pure=False,
        )
        return _DaskExecution(future)

    def prepare(self) -> None:
        return None

    def close(self) -> None:
        self.client.close()  # type: ignore[no-untyped-call]


@dataclass
class _Running:
    job_id: int
    attempt: int
    execution: Execution
    started: float
    time_limit_s: float | None


@dataclass
class LocalRunner:
    """Feeds queued jobs to a launcher (local processes by default) and watches them."""

    url: str
    queue: JobQueue
    max_workers: int = 2
    poll_s: float = 0.5
    launcher: Launcher = field(default_factory=ProcessLauncher)
    name: str = field(default_factory=lambda: f"{socket.gethostname()}:{os.getpid()}")

    def __post_init__(self) -> None:
        self._running: dict[int, _Running] = {}
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self.queue.requeue_expired()
        self.launcher.prepare()
        self.queue.on_enqueue(self._wake.set)
        self._thread = threading.Thread(target=self._loop, name="voyageur-jobs", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 10.0) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
        self.launcher.close()

    def _loop(self) -> None:
        last_sweep = 0.0
        while not self._stop.is_set():
            self._wake.clear()  # before claiming: a job queued from here on wakes the wait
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
            self._wake.wait(self.poll_s)  # a job queued here sets it: no poll to wait for
        # Shutting down: stop what runs and put it back in the queue, as a crash would (but
        # without waiting for the lease), so the next server start runs it again.
        for run in self._running.values():
            run.execution.stop()
            self.queue.release(run.job_id, self.name, run.attempt, "the server shut down")

    def _launch(self, job_id: int, attempt: int) -> None:
        with self.queue.sessions() as session:
            job = session.get(Job, job_id)
            limit = job.time_limit_s if job is not None else None
        execution = self.launcher.launch(
            Attempt(self.url, job_id, self.name, attempt, self.queue.lease_s, limit)
        )
        self._running[job_id] = _Running(job_id, attempt, execution, time.monotonic(), limit)

    def _watch(self) -> None:
        for job_id, run in list(self._running.items()):
            if not run.execution.running():
                reason = run.execution.failure()
                if reason:
                    self.queue.finish(job_id, self.name, run.attempt, status="failed", error=reason)
                del self._running[job_id]
                continue
            over = run.time_limit_s is not None and (
                time.monotonic() - run.started > run.time_limit_s
            )
            still_ours = self.queue.heartbeat(job_id, self.name, run.attempt)
            if over or not still_ours:
                run.execution.stop()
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
