"""Jobs run to completion on local processes and on a real Dask cluster; limits hold."""

from __future__ import annotations

import json
import time

import pytest
from distributed import LocalCluster
from fastapi.testclient import TestClient
from sqlalchemy.orm import sessionmaker

from server.api.app import create_app
from server.api.security import create_token
from server.db.engine import make_engine, migrate, session_scope
from server.settings import Settings
from shared.planning.generator import generate_instance
from tests.fixtures.instances import reference_cases

CASE = dict(reference_cases())["lake_4"]


def planner_client(tmp_path, **settings):
    url = f"sqlite:///{tmp_path / 'voyageur.db'}"
    migrate(url)
    engine = make_engine(url)
    with session_scope(sessionmaker(engine)) as s:
        token = create_token(s, "t", "planner")
    engine.dispose()
    app = create_app(Settings(database_url=url, job_poll_s=0.1, **settings))
    return TestClient(app), {"Authorization": f"Bearer {token}"}


def wait(client, headers, job_id, statuses=("succeeded", "failed", "cancelled"), timeout=90):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{job_id}", headers=headers).json()
        if job["status"] in statuses:
            return job
        time.sleep(0.2)
    raise AssertionError(f"job {job_id} still {job['status']}")


def submit(client, headers, document, **body):
    instance = client.post("/v1/instances", json=document, headers=headers).json()
    return client.post(
        "/v1/plan-jobs", json={"instance_id": instance["id"], **body}, headers=headers
    ).json()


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
    hard = json.loads(generate_instance(4, 8, 14).to_json())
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
