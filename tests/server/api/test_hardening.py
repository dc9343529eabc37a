"""The server as an attacker and a careless client find it, on SQLite and PostgreSQL: no fetch
an admin did not allow, no server path or traceback for non-admins, no 5xx on bad input."""

from __future__ import annotations

import datetime as dt
import json
import socket
import time
from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient
from sqlalchemy.orm import sessionmaker

from server.api.security import create_token
from server.app import create_app
from server.db.engine import make_engine, session_scope
from server.db.models import utcnow
from server.settings import Settings
from tests.fixtures.databases import issue_tokens
from tests.fixtures.waiting import wait_until


@pytest.fixture(scope="module")
def listener() -> Iterator[socket.socket]:
    """A loopback port standing for anything on the server's network (a database, say)."""
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        server.settimeout(0.5)
        yield server


@pytest.fixture(scope="module")
def tokens(database_url):
    return issue_tokens(database_url, "viewer", "planner", "admin")


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("hardening")


@pytest.fixture(scope="module")
def client(database_url, tokens, data_dir) -> Iterator[TestClient]:
    settings = Settings(
        database_url=database_url,
        data_dir=data_dir,
        public_read=True,
        workers=1,
        job_poll_s=0.1,
    )
    with TestClient(create_app(settings)) as c:
        yield c


def auth(tokens, role):
    return {"Authorization": f"Bearer {tokens[role]}"}


@pytest.fixture(scope="module")
def area(client, tokens) -> int:
    made = client.post(
        "/v1/areas",
        json={"name": "Hardening lake", "bbox": [7.0, 46.0, 7.02, 46.02]},
        headers=auth(tokens, "planner"),
    )
    assert made.status_code == 201, made.text
    return int(made.json()["id"])


def _wait(client, tokens, job_id, role="admin"):
    def ended():
        job = client.get(f"/v1/jobs/{job_id}", headers=auth(tokens, role)).json()
        return job if job["status"] in {"succeeded", "failed", "cancelled"} else None

    return wait_until(ended, 30, f"job {job_id} to end", 0.1)


def test_stac_apis_come_from_the_admins_allow_list(client, tokens, area, listener):
    port = listener.getsockname()[1]
    for url, body in (
        (f"/v1/areas/{area}/imagery-jobs", {}),
        (
            "/v1/lake-jobs",
            {
                "bbox": [7.0, 46.0, 7.02, 46.02],
                "start": [7.01, 46.01],
                "targets": [[7.005, 46.005]],
            },
        ),
    ):
        refused = client.post(
            url,
            json=body | {"stac_url": f"http://127.0.0.1:{port}/"},
            headers=auth(tokens, "planner"),
        )
        assert refused.status_code == 422, refused.text
        (detail,) = refused.json()["detail"]
        assert detail["loc"] == ["body", "stac_url"]
        assert "earth-search" in detail["msg"] and "VOYAGEUR_STAC_URLS" in detail["msg"]
    with pytest.raises(TimeoutError):
        listener.accept()  # no connection was made


def test_non_admins_see_one_line_errors_without_server_paths(client, tokens, area, data_dir):
    missing = data_dir / "catalogs" / "no-such-catalogue"
    job = client.post(
        f"/v1/areas/{area}/imagery-jobs",
        json={"catalog": str(missing)},
        headers=auth(tokens, "planner"),
    ).json()
    full = _wait(client, tokens, job["id"])
    assert full["status"] == "failed"
    assert str(missing) in full["error"] and "traceback" in full["result"]
    assert "folder" in full["params"]
    anonymous: dict[str, str] = {}
    for headers in (anonymous, auth(tokens, "viewer"), auth(tokens, "planner")):
        seen = client.get(f"/v1/jobs/{job['id']}", headers=headers).json()
        listed = next(
            j for j in client.get("/v1/jobs", headers=headers).json() if j["id"] == job["id"]
        )
        logs = client.get(f"/v1/jobs/{job['id']}/logs", headers=headers).json()
        for shown in (seen, listed):
            assert "no-such-catalogue" in shown["error"], shown["error"]  # still says what
            assert str(data_dir) not in shown["error"] and "\n" not in shown["error"]
            assert shown["result"] is None or "traceback" not in shown["result"]
            assert "folder" not in shown["params"]
        assert all(str(data_dir) not in entry["message"] for entry in logs)


def test_checking_points_on_water_needs_a_planner(client, tokens):
    body = {"points": [[7.01, 46.01]]}
    url = "/v1/imagery-runs/999999/snap"
    assert client.post(url, json=body).status_code == 401  # anonymous, though reads are open
    assert client.post(url, json=body, headers=auth(tokens, "viewer")).status_code == 403
    assert client.post(url, json=body, headers=auth(tokens, "planner")).status_code == 404


@pytest.mark.databases
def test_tokens_may_expire_and_expired_tokens_get_401(client, database_url):
    engine = make_engine(database_url)
    with session_scope(sessionmaker(engine)) as s:
        gone = create_token(s, "last-season", "viewer", expires_at=utcnow() - dt.timedelta(1))
        soon = create_token(s, "today", "viewer", expires_at=utcnow() + dt.timedelta(seconds=2))
    engine.dispose()
    refused = client.get("/v1/jobs", headers={"Authorization": f"Bearer {gone}"})
    assert refused.status_code == 401 and "expired" in refused.json()["detail"]
    for path in ("/v1/jobs", "/v1/me"):  # a sync route and a cached async one
        assert client.get(path, headers={"Authorization": f"Bearer {soon}"}).status_code == 200
    time.sleep(2.2)
    for path in ("/v1/jobs", "/v1/me"):  # the cache never keeps a token past its expiry
        late = client.get(path, headers={"Authorization": f"Bearer {soon}"})
        assert late.status_code == 401 and "expired" in late.json()["detail"], late.text


@pytest.mark.databases
def test_timestamps_carry_their_time_zone_on_both_databases(client, tokens, area):
    job = client.post(
        f"/v1/areas/{area}/imagery-jobs", json={"years": [2020]}, headers=auth(tokens, "planner")
    ).json()
    client.post(f"/v1/jobs/{job['id']}/cancel", headers=auth(tokens, "planner"))
    for stamp in (job["created_at"], client.get(f"/v1/jobs/{job['id']}").json()["created_at"]):
        assert dt.datetime.fromisoformat(stamp).utcoffset() == dt.timedelta(0), stamp


# Bad input: 4xx naming the field, never 5xx, the same on both databases.

TINY = {
    "nodes": [{"id": 0}, {"id": 1}],
    "edges": [{"u": 0, "v": 1, "cost": 10}],
    "start": 0,
    "targets": [1],
}


def _raw(client, tokens, path, text, role="planner"):
    """POST a JSON text as written (json.dumps would refuse NaN, or escape differently)."""
    headers = auth(tokens, role) | {"Content-Type": "application/json"}
    return client.post(path, content=text.encode("utf-8", "surrogatepass"), headers=headers)


@pytest.mark.parametrize("number", ["NaN", "Infinity", "-Infinity", "1e999"])
def test_numbers_that_are_not_finite_get_422_naming_the_field(client, tokens, number):
    instance = json.dumps(TINY).replace('"cost": 10', f'"cost": {number}')
    refused = _raw(client, tokens, "/v1/instances", instance)
    assert refused.status_code == 422, refused.text
    assert any(d["loc"][-1] == "cost" for d in refused.json()["detail"]), refused.text
    area = f'{{"name": "x", "bbox": [7.0, 46.0, 7.02, {number}]}}'
    refused = _raw(client, tokens, "/v1/areas", area)
    assert refused.status_code == 422 and "bbox" in refused.text, refused.text


def test_a_nan_coordinate_in_a_mission_gets_422(client, tokens, area):
    mission = f'{{"area_id": {area}, "start": [7.01, NaN], "targets": [[7.005, 46.005]]}}'
    refused = _raw(client, tokens, "/v1/missions", mission)
    assert refused.status_code == 422, refused.text
    assert refused.json()["detail"][0]["loc"] == ["body", "start", 1]


@pytest.mark.parametrize(
    ("text", "why"),
    [("Lake \\ud800", "surrogate"), ("Lake \\u0000", "NUL"), ("L" * 201, "200 characters")],
)
def test_bad_names_get_422_naming_the_field(client, tokens, text, why):
    refused = _raw(client, tokens, "/v1/areas", f'{{"name": "{text}", "bbox": [7, 46, 7.1, 46.1]}}')
    assert refused.status_code == 422, refused.text
    assert refused.json()["detail"][0]["loc"] == ["body", "name"] and why in refused.text
    instance = json.dumps(TINY | {"name": "@"}).replace('"@"', f'"{text}"')
    refused = _raw(client, tokens, "/v1/instances", instance)
    assert refused.status_code == 422, refused.text
    assert refused.json()["detail"][0]["loc"] == ["body", "name"] and why in refused.text
    if why != "200 characters":  # node ids are no column: any length, but text
        node = json.dumps(TINY).replace('"targets": [1]', f'"targets": [1, "{text}"]')
        refused = _raw(client, tokens, "/v1/instances", node)
        assert refused.status_code == 422, refused.text
        assert refused.json()["detail"][0]["loc"] == ["body", "targets", 1], refused.text


def test_large_invalid_input_is_not_echoed(client, tokens):
    body = json.dumps(TINY | {"edges": "x" * 100_000})
    refused = _raw(client, tokens, "/v1/instances", body)
    assert refused.status_code == 422 and len(refused.content) < 2000, len(refused.content)


@pytest.mark.databases
def test_concurrent_registrations_of_one_name_get_409_not_500(client, tokens):
    from concurrent.futures import ThreadPoolExecutor

    def register(_):
        return client.post("/v1/boats", json={"name": "RACE-1"}, headers=auth(tokens, "admin"))

    with ThreadPoolExecutor(20) as pool:
        codes = sorted(r.status_code for r in pool.map(register, range(20)))
    assert codes == [201] + [409] * 19, codes


# Ceilings on work: every job bounded, stated in the schema.


def test_every_job_runs_under_a_time_limit_within_the_servers_ceiling(client, tokens):
    made = client.post("/v1/instances", json=TINY, headers=auth(tokens, "planner")).json()
    plain = client.post(
        "/v1/plan-jobs", json={"instance_id": made["id"]}, headers=auth(tokens, "planner")
    )
    assert plain.status_code == 202 and plain.json()["time_limit_s"] == 3600  # the ceiling
    for body, field in (
        ({"time_limit_s": 1e6}, "time_limit_s"),
        ({"parameters": {"time_limit_s": 4.6e16}}, "time_limit_s"),
    ):
        refused = client.post(
            "/v1/plan-jobs",
            json={"instance_id": made["id"]} | body,
            headers=auth(tokens, "planner"),
        )
        assert refused.status_code == 422, refused.text
        assert refused.json()["detail"][0]["loc"][-1] == field
        assert "VOYAGEUR_MAX_JOB_SECONDS" in refused.text
    studies: list[tuple[dict[str, float], str]] = [
        ({"processes": 64}, "VOYAGEUR_MAX_JOB_PROCESSES"),
        ({"time_limit_s": 4.6e16}, "VOYAGEUR_MAX_INSTANCE_SECONDS"),
    ]
    for study, variable in studies:
        refused = client.post("/v1/studies", json=study, headers=auth(tokens, "planner"))
        assert refused.status_code == 422 and variable in refused.text, refused.text


def test_the_openapi_schema_states_the_configured_ceilings(client):
    schemas = client.get("/openapi.json").json()["components"]["schemas"]

    def maximum(model, prop):
        spec = next(v for k, v in schemas.items() if k.split("-")[0] == model)["properties"][prop]
        return next(s["maximum"] for s in spec.get("anyOf", [spec]) if "maximum" in s)

    assert maximum("StudyIn", "processes") == 2
    assert maximum("StudyIn", "time_limit_s") == 60
    assert maximum("PlanJobIn", "time_limit_s") == 3600
    assert maximum("SolverParameters", "time_limit_s") == 3600


def test_a_method_the_path_lacks_gets_405_naming_every_method_it_has(client):
    # Starlette named only the first matching route's methods (and FastAPI 0.168 none).
    refused = client.delete("/v1/areas")
    assert refused.status_code == 405
    assert refused.headers["allow"] == "GET, HEAD, POST" and "use GET, HEAD, POST" in refused.text
    assert client.delete("/v1/jobs").headers["allow"] == "GET, HEAD"
