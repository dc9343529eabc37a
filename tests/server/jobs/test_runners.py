"""Jobs run to completion on local processes and on a real Dask cluster; limits hold."""

from __future__ import annotations

import json

import pytest
from distributed import LocalCluster

from shared.planning.generator import generate_instance
from tests.fixtures.instances import reference_cases
from tests.fixtures.jobs import planner_client, submit, wait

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
