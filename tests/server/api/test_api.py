"""The REST API on SQLite and PostgreSQL: tokens and roles, validation, plan jobs, policies."""

from __future__ import annotations

import json
import time

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from tests.fixtures.databases import issue_tokens
from tests.fixtures.instances import reference_cases

CASES = dict(reference_cases())


@pytest.fixture(scope="module")
def tokens(database_url):
    return issue_tokens(database_url, "viewer", "planner", "admin", boat="ASV-1")


@pytest.fixture(scope="module")
def client(database_url, tokens):
    settings = Settings(
        database_url=database_url, workers=1, job_poll_s=0.1, max_request_bytes=200_000
    )
    with TestClient(create_app(settings)) as c:
        yield c


def auth(tokens, role):
    return {"Authorization": f"Bearer {tokens[role]}"}


def wait_job(client, tokens, job_id, timeout=90):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        state = client.get(f"/v1/jobs/{job_id}", headers=auth(tokens, "viewer")).json()
        if state["status"] in {"succeeded", "failed", "cancelled"}:
            return state
        time.sleep(0.2)
    raise AssertionError(state)


@pytest.mark.databases
def test_health_names_the_database(client, database_url):
    body = client.get("/healthz").json()
    assert body["database"] == ("sqlite" if database_url.startswith("sqlite") else "postgresql")


def test_plan_job_runs_to_an_optimal_stored_policy(client, tokens):
    case = CASES["sparse_2"]
    made = client.post("/v1/instances", json=case, headers=auth(tokens, "planner"))
    assert made.status_code == 201, made.text
    instance_id = made.json()["id"]
    job = client.post(
        "/v1/plan-jobs", json={"instance_id": instance_id}, headers=auth(tokens, "planner")
    )
    assert job.status_code == 202 and job.json()["status"] == "queued"
    state = wait_job(client, tokens, job.json()["id"])
    assert state["status"] == "succeeded", state
    assert state["progress"] == 1.0 and state["attempts"] == 1
    policy = client.get(
        f"/v1/policies/{state['result']['policy_id']}", headers=auth(tokens, "viewer")
    ).json()
    optimum = case["reference"]["optimal_expected_cost"]
    assert policy["expected_cost"] == pytest.approx(optimum, rel=1e-6)
    assert policy["document"]["root"]["path"][0] == case["start"]
    assert policy["statistics"]["contingencies"] >= 1


def test_an_instance_whose_costs_disagree_with_its_geometry_is_stored_with_a_warning(
    client, tokens
):
    case = json.loads(json.dumps(CASES["lake_3"]))
    assert (
        client.post("/v1/instances", json=case, headers=auth(tokens, "planner")).json()["warnings"]
        == []
    ), "the fixture's costs are its geometry"
    for edge in case["edges"]:
        if {edge["u"], edge["v"]} == {9, 10}:
            edge["cost"] = 1759.0  # as the shared case had it: a third of the straight line
    made = client.post("/v1/instances", json=case, headers=auth(tokens, "planner")).json()
    assert made["warnings"] == [
        "edge 9-10 costs 1,759 m but its nodes are 5,863 m apart in a straight line, and no "
        "waterway is shorter: correct the cost or the node coordinates"
    ]
    again = client.get(f"/v1/instances/{made['id']}", headers=auth(tokens, "viewer")).json()
    assert again["warnings"] == made["warnings"]


def test_tokens_and_roles(client, tokens):
    case = CASES["toy_one_shortcut"]
    assert client.post("/v1/instances", json=case).status_code == 401
    bad = client.post("/v1/instances", json=case, headers={"Authorization": "Bearer nope"})
    assert bad.status_code == 401 and "unknown" in bad.json()["detail"]
    viewer = client.post("/v1/instances", json=case, headers=auth(tokens, "viewer"))
    assert viewer.status_code == 403 and "planner role" in viewer.json()["detail"]
    boat = client.post("/v1/instances", json=case, headers=auth(tokens, "boat"))
    assert boat.status_code == 403
    assert client.post("/v1/instances", json=case, headers=auth(tokens, "admin")).status_code == 201
    assert client.get("/v1/jobs").status_code == 401  # reads need a token by default


def test_bad_input_is_422_naming_the_field(client, tokens):
    bad = {"nodes": [{"id": 0}], "edges": [{"u": 0, "v": 5, "cost": 1}], "start": 0, "targets": []}
    response = client.post("/v1/instances", json=bad, headers=auth(tokens, "planner"))
    assert response.status_code == 422
    assert "edges[0].v: node 5 is not in nodes" in json.dumps(response.json())
    missing = client.post(
        "/v1/plan-jobs", json={"instance_id": 99_999}, headers=auth(tokens, "planner")
    )
    assert missing.status_code == 422 and "does not exist" in missing.text
    params = client.post(
        "/v1/plan-jobs",
        json={"instance_id": 1, "parameters": {"speed": 1}},
        headers=auth(tokens, "planner"),
    )
    assert params.status_code == 422 and "speed" in params.text
    assert client.get("/v1/policies/123456", headers=auth(tokens, "viewer")).status_code == 404


def test_limits_are_stated(client, tokens):
    k = 21
    big = {
        "nodes": [{"id": i} for i in range(k + 1)],
        "edges": [{"u": i, "v": i + 1, "cost": 1, "p_block": 0.5} for i in range(k)],
        "start": 0,
        "targets": [k],
    }
    response = client.post("/v1/instances", json=big, headers=auth(tokens, "planner"))
    assert response.status_code == 422 and "the limit is 20" in response.text
    huge = "x" * 300_000
    response = client.post(
        "/v1/instances",
        content=huge,
        headers={**auth(tokens, "planner"), "content-type": "application/json"},
    )
    assert response.status_code == 413 and "over the limit" in response.text


def test_batch_study_gives_a_regret_table_and_plot(client, tokens):
    body = {"suite": {"max_edges": 2, "max_targets": 3, "per_cell": 1}, "processes": 2}
    job = client.post("/v1/studies", json=body, headers=auth(tokens, "planner")).json()
    state = wait_job(client, tokens, job["id"], timeout=120)
    assert state["status"] == "succeeded", state
    study_id = state["result"]["study_id"]
    study = client.get(f"/v1/studies/{study_id}", headers=auth(tokens, "viewer")).json()
    assert study["summary"]["instances"] == 4 and study["summary"]["exact"] == 4
    assert study["summary"]["pcctp_mean_regret"] <= study["summary"]["greedy_mean_regret"]
    table = client.get(f"/v1/studies/{study_id}/regret.csv", headers=auth(tokens, "viewer"))
    assert table.headers["content-type"].startswith("text/csv")
    lines = table.text.strip().splitlines()
    assert len(lines) == 5 and lines[0].startswith("name,targets,stochastic_edges")
    picture = client.get(f"/v1/studies/{study_id}/regret.png", headers=auth(tokens, "viewer"))
    assert picture.content[:8] == b"\x89PNG\r\n\x1a\n"


def test_study_size_is_limited(client, tokens):
    body = {"suite": {"max_edges": 16, "max_targets": 12, "per_cell": 1000}}
    response = client.post("/v1/studies", json=body, headers=auth(tokens, "planner"))
    assert response.status_code == 422 and "the limit is 5000" in response.text


def test_comparison_job_and_job_logs(client, tokens):
    case = CASES["lake_1"]
    instance = client.post("/v1/instances", json=case, headers=auth(tokens, "planner")).json()
    job = client.post(
        "/v1/comparison-jobs", json={"instance_id": instance["id"]}, headers=auth(tokens, "planner")
    ).json()
    done = wait_job(client, tokens, job["id"])
    assert done["status"] == "succeeded", done
    result = done["result"]
    assert result["privileged"]["expected_cost"] == pytest.approx(
        case["reference"]["privileged_expected_cost"], rel=1e-6
    )
    for method in ("greedy", "tsp", "cr"):
        assert result[method]["expected_cost"] >= result["pcctp"]["expected_cost"] - 1e-6
    logs = client.get(f"/v1/jobs/{job['id']}/logs", headers=auth(tokens, "viewer")).json()
    assert [entry["message"].split()[0] for entry in logs] == ["attempt", "succeeded"]
