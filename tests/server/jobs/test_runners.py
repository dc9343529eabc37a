"""Jobs run to completion on local processes and on a real Dask cluster; limits hold; a
local job starts in a process that waited for it, and at once."""

from __future__ import annotations

import os
import signal
import time

import psutil
import pytest
from distributed import LocalCluster
from sqlalchemy.orm import sessionmaker

from server.db.engine import make_engine
from server.db.models import Job
from server.jobs.params import PlanParams
from server.jobs.queue import JobQueue
from server.jobs.runner import Attempt, ProcessLauncher, execute_isolated
from tests.fixtures.instances import hard_instance, reference_cases
from tests.fixtures.jobs import planner_client, submit, wait
from tests.fixtures.waiting import wait_until

CASE = dict(reference_cases())["lake_4"]


@pytest.fixture(scope="module")
def cluster():
    with LocalCluster(
        n_workers=1, threads_per_worker=2, processes=True, dashboard_address=None, host="127.0.0.1"
    ) as c:
        yield c


def test_jobs_run_on_a_dask_cluster(tmp_path, cluster):
    client, headers = planner_client(tmp_path, workers=2, dask_scheduler=cluster.scheduler_address)
    with client:
        jobs = [submit(client, headers, CASE) for _ in range(2)]
        done = [wait(client, headers, j["id"]) for j in jobs]
    assert [d["status"] for d in done] == ["succeeded", "succeeded"]
    optimum = CASE["reference"]["optimal_expected_cost"]
    assert all(d["result"]["expected_cost"] == pytest.approx(optimum, rel=1e-6) for d in done)


def test_time_limit_and_cancellation_on_local_processes(tmp_path):
    client, headers = planner_client(tmp_path, workers=1)
    hard = hard_instance()
    with client:
        limited = submit(client, headers, hard, time_limit_s=1.5, parameters={"time_limit_s": 60})
        failed = wait(client, headers, limited["id"])
        assert failed["status"] == "failed"
        assert "time limit of 1.5 s exceeded" in failed["error"]
        running = submit(client, headers, hard, parameters={"time_limit_s": 60})
        wait(client, headers, running["id"], statuses=("running",))
        queued = submit(client, headers, CASE)  # waits behind it: one worker
        assert (
            client.post(f"/v1/jobs/{queued['id']}/cancel", headers=headers).json()["status"]
            == "cancelled"
        )
        client.post(f"/v1/jobs/{running['id']}/cancel", headers=headers)
        assert wait(client, headers, running["id"])["status"] == "cancelled"
        assert client.get(f"/v1/jobs/{queued['id']}", headers=headers).json()["attempts"] == 0


def _queued_plan(tmp_path, document=CASE) -> tuple[str, JobQueue, int, int]:
    """A plan job claimed by worker "w" on a fresh database: (url, queue, job, attempt)."""
    client, headers = planner_client(tmp_path, workers=0)
    with client:
        instance = client.post("/v1/instances", json=document, headers=headers).json()
    url = f"sqlite:///{tmp_path / 'voyageur.db'}"
    queue = JobQueue(sessionmaker(make_engine(url)), lease_s=20)
    queue.enqueue(PlanParams(instance_id=instance["id"]))
    claimed = queue.claim("w")
    assert claimed is not None
    return url, queue, *claimed


def _status(queue: JobQueue, job_id: int) -> str:
    with queue.sessions() as s:
        job = s.get(Job, job_id)
        assert job is not None
        return job.status


def test_a_job_runs_in_the_process_that_waited_for_it(tmp_path):
    url, queue, job_id, attempt = _queued_plan(tmp_path)
    launcher = ProcessLauncher()
    launcher.prepare()
    waiting = launcher.waiting_pid
    assert waiting is not None and psutil.pid_exists(waiting)
    try:
        execution = launcher.launch(Attempt(url, job_id, "w", attempt, 20, None))
        # The job went to the process started before it (its imports done), and a fresh one
        # waits for the next: still one process per job.
        assert execution.process.pid == waiting  # type: ignore[attr-defined]
        assert launcher.waiting_pid not in (None, waiting)
        wait_until(lambda: not execution.running(), 60, "the job's process to end")
        assert execution.failure() is None
        assert _status(queue, job_id) == "succeeded"
        spare = psutil.Process(launcher.waiting_pid)
    finally:
        launcher.close()
    assert not spare.is_running() or spare.status() == psutil.STATUS_ZOMBIE


def test_a_waiting_process_that_died_is_replaced_and_the_job_still_runs(tmp_path):
    url, queue, job_id, attempt = _queued_plan(tmp_path)
    launcher = ProcessLauncher()
    launcher.prepare()
    dead = launcher.waiting_pid
    assert dead is not None
    os.kill(dead, signal.SIGKILL)  # the OOM killer, an operator's kill -9
    wait_until(lambda: launcher._spare.poll() is not None, 10, "the kill")  # type: ignore[union-attr]
    try:
        execution = launcher.launch(Attempt(url, job_id, "w", attempt, 20, None))
        assert execution.process.pid != dead  # type: ignore[attr-defined]
        wait_until(lambda: not execution.running(), 60, "the job's process to end")
        assert _status(queue, job_id) == "succeeded"
    finally:
        launcher.close()


def test_a_job_queued_through_the_server_starts_without_waiting_for_the_poll(tmp_path):
    # The runner looks for queued jobs every 5 minutes here; a job queued through the API
    # wakes it. Before, the job waited for the next look (0.5 s by default).
    client, headers = planner_client(tmp_path, workers=1, job_poll_s=300)
    with client:
        time.sleep(0.5)  # the runner's first look is over: it now sleeps
        done = wait(client, headers, submit(client, headers, CASE)["id"], timeout=60)
    assert done["status"] == "succeeded", done


def test_a_dask_task_stopping_its_job_for_the_time_limit_says_so(tmp_path):
    """The Dask task and the runner's watch enforce the same limit; when the task notices
    first it said "job process died (exit code -15)", the SIGTERM it had sent itself."""
    url, _, job_id, attempt = _queued_plan(tmp_path, hard_instance())
    with pytest.raises(RuntimeError, match=r"time limit of 1 s exceeded"):
        execute_isolated(Attempt(url, job_id, "w", attempt, 20, 1.0), poll_s=0.1)
