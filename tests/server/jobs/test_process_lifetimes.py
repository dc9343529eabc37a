"""Job processes never outlive their server or their job, on local processes and on Dask.

Each test runs a real `voyageur server serve` (or a real Dask cluster) and watches the real
processes with psutil: a job is never run twice, a cancelled study leaves no pool behind, a
job that a shutdown interrupted is requeued, not failed.
"""

from __future__ import annotations

import contextlib
import os
import signal
import time

import httpx
import psutil
import pytest
from distributed import LocalCluster

from shared.net import free_port
from tests.fixtures.databases import issue_tokens
from tests.fixtures.instances import hard_instance, reference_cases
from tests.fixtures.jobs import planner_client, submit, wait
from tests.fixtures.servers import start_server
from tests.fixtures.waiting import wait_until

HARD = hard_instance()


@pytest.fixture
def served(tmp_path):
    """A server with one worker, a planner's headers, and its base URL."""
    token = issue_tokens(f"sqlite:///{tmp_path / 'voyageur.db'}", "planner")["planner"]
    port = free_port()
    server = start_server(tmp_path, port)
    yield server, {"Authorization": f"Bearer {token}"}, f"http://127.0.0.1:{port}", tmp_path
    if server.poll() is None:
        os.killpg(server.pid, signal.SIGKILL)
        server.wait()


def _job_when(base, headers, job_id, statuses, timeout=120.0):
    """The job once its status is one of `statuses`."""

    def seen():
        job = httpx.get(f"{base}/v1/jobs/{job_id}", headers=headers).json()
        return job if job["status"] in statuses else None

    return wait_until(seen, timeout, f"job {job_id} to be {' or '.join(sorted(statuses))}", 0.1)


def _plan(base, headers, document, **body):
    instance = httpx.post(f"{base}/v1/instances", json=document, headers=headers).json()
    return httpx.post(
        f"{base}/v1/plan-jobs", json={"instance_id": instance["id"], **body}, headers=headers
    ).json()


def _descendants(pid: int, settle_s: float = 1.0) -> list[psutil.Process]:
    """The process's children and theirs, once they have had a moment to start."""
    time.sleep(settle_s)
    return psutil.Process(pid).children(recursive=True)


def _alive_after(processes: list[psutil.Process], timeout: float = 10.0) -> list[int]:
    _, alive = psutil.wait_procs(processes, timeout=timeout)
    return [p.pid for p in alive]


def _job_with_pool(server_pid: int) -> list[psutil.Process]:
    """The study's job process and its two pool workers (not the spare beside them, which
    waits for the next job), once all three are there."""
    for job in psutil.Process(server_pid).children():
        with contextlib.suppress(psutil.NoSuchProcess):
            workers = job.children(recursive=True)
            if len(workers) >= 2:
                return [job, *workers]
    return []


def test_killing_the_server_kills_its_job_processes(served):
    server, headers, base, _ = served
    job = _plan(base, headers, HARD, parameters={"time_limit_s": 60})
    _job_when(base, headers, job["id"], {"running"}, 60)
    children = _descendants(server.pid)
    assert children, "the job runs in a process of its own"
    # The process waiting for the next job is among them, and dies with the server too.
    assert any("--spare" in p.cmdline() for p in children), [p.cmdline() for p in children]
    os.kill(server.pid, signal.SIGKILL)  # the server alone, not its group
    server.wait()
    # Before the fix the job process kept solving, and ran again after a restart.
    assert _alive_after(children) == []


def test_cancelling_a_study_ends_its_pool(served):
    server, headers, base, _ = served
    study = httpx.post(
        f"{base}/v1/studies",
        json={"suite": {"per_cell": 50, "max_edges": 8, "max_targets": 8}, "processes": 2},
        headers=headers,
    ).json()
    _job_when(base, headers, study["id"], {"running"}, 60)
    pool = wait_until(lambda: _job_with_pool(server.pid), 60, "the study's pool", 0.5)
    httpx.post(f"{base}/v1/jobs/{study['id']}/cancel", headers=headers)
    assert _job_when(base, headers, study["id"], {"cancelled"})["status"] == "cancelled"
    assert _alive_after(pool) == []  # before the fix 2 pool processes stayed


def test_a_job_interrupted_by_shutdown_is_requeued_and_runs_again(served):
    server, headers, base, data_dir = served
    job = _plan(base, headers, HARD, parameters={"time_limit_s": 3})
    _job_when(base, headers, job["id"], {"running"}, 60)
    time.sleep(0.5)
    os.killpg(server.pid, signal.SIGTERM)  # a service manager stopping the server's group
    server.wait(timeout=60)
    port = int(base.rsplit(":", 1)[1])
    restarted = start_server(data_dir, port)
    try:
        done = _job_when(base, headers, job["id"], {"succeeded", "failed"})
        assert done["status"] == "succeeded", done  # before the fix: failed, for good
        assert done["attempts"] == 2
        logs = httpx.get(f"{base}/v1/jobs/{job['id']}/logs", headers=headers).json()
        assert any("server shut down" in entry["message"] for entry in logs), logs
    finally:
        os.killpg(restarted.pid, signal.SIGKILL)
        restarted.wait()


def _cpu_percent(pid: int, interval: float = 1.5) -> float:
    """CPU used by a process and its children over `interval` (100 = one core)."""
    processes = [psutil.Process(pid), *psutil.Process(pid).children(recursive=True)]
    for p in processes:
        p.cpu_percent(None)
    time.sleep(interval)
    total = 0.0
    for p in processes:
        with contextlib.suppress(psutil.NoSuchProcess):
            total += p.cpu_percent(None)
    return total


def _job_processes(pid: int, job_id: int) -> list[psutil.Process]:
    """The processes under `pid` that run job `job_id` (`python -m server.jobs.child ID ...`)."""
    found = []
    for p in psutil.Process(pid).children(recursive=True):
        with contextlib.suppress(psutil.NoSuchProcess):
            args = p.cmdline()
            if args[2:4] == ["server.jobs.child", str(job_id)]:
                found.append(p)
    return found


def test_a_dask_job_over_its_time_limit_stops_on_the_worker(tmp_path):
    case = dict(reference_cases())["lake_4"]
    with LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None, host="127.0.0.1"
    ) as cluster:
        (worker,) = cluster.workers.values()
        client, headers = planner_client(
            tmp_path, workers=2, dask_scheduler=cluster.scheduler_address
        )
        with client:
            # A first job warms the worker: its imports are not the solver's CPU. (On a busy
            # machine they took 8 s, and the check below saw them instead of the solver.)
            first = wait(client, headers, submit(client, headers, case)["id"], timeout=90)
            assert first["status"] == "succeeded", first
            limited = submit(client, headers, HARD, time_limit_s=4, parameters={"time_limit_s": 60})
            solvers = wait_until(
                lambda: _job_processes(worker.process.pid, limited["id"]),
                30,
                "the job's process to start on the worker",
                0.1,
            )
            failed = wait(client, headers, limited["id"])
            assert failed["status"] == "failed" and "time limit" in failed["error"]
            # Before the fix the task kept solving on the worker: a whole core, for a minute.
            # Now its process ends within one of the task's looks at the job.
            assert _alive_after(solvers, timeout=15) == []
            samples = []
            for _ in range(8):
                samples.append(_cpu_percent(worker.process.pid, interval=1.0))
                if samples[-1] < 30:
                    break
            assert samples[-1] < 30, samples
            after = wait(client, headers, submit(client, headers, case)["id"], timeout=45)
            assert after["status"] == "succeeded", after
