"""Lake studies through the REST API, on SQLite and PostgreSQL: submit, follow, download,
open a lake's policy; refusals in words; a server killed mid-study resumes it."""

from __future__ import annotations

import io
import os
import signal
import time

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select
from sqlalchemy.orm import sessionmaker

from server.api.security import create_token
from server.app import create_app
from server.db.engine import make_engine, migrate, session_scope
from server.db.models import LakeStudyLake
from server.settings import Settings
from shared.net import free_port
from tests.fixtures.databases import issue_tokens
from tests.fixtures.servers import start_server

SMALL = {"target_sets": 2, "min_targets": 2, "max_targets": 4, "imagery": {"scenes": 6}}


@pytest.fixture(scope="module")
def tokens(database_url):
    return issue_tokens(database_url, "viewer", "planner")


@pytest.fixture(scope="module")
def client(database_url, tokens, tmp_path_factory):
    settings = Settings(
        database_url=database_url,
        data_dir=tmp_path_factory.mktemp("data"),
        workers=1,
        job_poll_s=0.1,
    )
    with TestClient(create_app(settings)) as c:
        yield c


def auth(tokens, role):
    return {"Authorization": f"Bearer {tokens[role]}"}


def _finish(client, tokens, study_id, timeout=300):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        study = client.get(f"/v1/lake-studies/{study_id}", headers=auth(tokens, "viewer")).json()
        if study["job"]["status"] in {"succeeded", "failed", "cancelled"}:
            return study
        time.sleep(0.3)
    raise AssertionError(study)


@pytest.mark.databases
def test_a_lake_study_runs_every_lake_and_opens_each_policy(client, tokens):
    body = {"max_lakes": 2, **SMALL}
    created = client.post("/v1/lake-studies", json=body, headers=auth(tokens, "planner"))
    assert created.status_code == 202, created.text
    assert created.json()["lakes_total"] == 2
    study = _finish(client, tokens, created.json()["id"])
    assert study["job"]["status"] == "succeeded", study["job"]
    assert study["lakes_finished"] == 2
    assert [lake["name"] for lake in study["lakes"]] == ["Berg Lakes", "Harlequin Lake"]
    summary = study["summary"]
    assert summary["instances"] == 4 and [t["targets"] for t in summary["by_targets"]] == [2, 4]
    viewer = auth(tokens, "viewer")
    for lake in study["lakes"]:
        assert lake["status"] == "done" and lake["gain_m"] is not None
        for entry in lake["sets"]:
            # The web map opens each set's policy on its lake graph.
            policy = client.get(f"/v1/policies/{entry['policy_id']}", headers=viewer).json()
            assert policy["expected_cost"] == pytest.approx(entry["pcctp_cost_m"])
            assert policy["graph_id"] == entry["graph_id"]
            graph = client.get(f"/v1/graphs/{entry['graph_id']}", headers=viewer).json()
            assert graph["geojson"]["features"]
    table = client.get(f"/v1/lake-studies/{study['id']}.csv", headers=viewer)
    assert table.headers["content-type"].startswith("text/csv")
    lines = table.text.strip().splitlines()
    assert len(lines) == 5 and lines[1].startswith("0,Berg Lakes,0,2,")
    import pyarrow.parquet as pq

    parquet = client.get(f"/v1/lake-studies/{study['id']}.parquet", headers=viewer)
    assert pq.read_table(io.BytesIO(parquet.content)).num_rows == 4
    figure = client.get(f"/v1/lake-studies/{study['id']}.png", headers=viewer)
    assert figure.content[:8] == b"\x89PNG\r\n\x1a\n"
    lakes = client.get(f"/v1/lake-studies/{study['id']}/lakes.geojson", headers=viewer).json()
    assert [f["properties"]["status"] for f in lakes["features"]] == ["done", "done"]


@pytest.mark.parametrize(
    ("body", "field", "words"),
    [
        ({"lakes": {"type": "Feature"}}, "lakes", "expected a GeoJSON FeatureCollection"),
        ({"lakes": "ontario"}, "body", "no bundled lake set 'ontario'"),
        ({"min_km": 20.0, "max_km": 5.0}, "body", "min_km 20 is above max_km 5"),
        ({"processes": 9}, "processes", "over this server's ceiling of 2"),
        ({"time_limit_s": 600}, "time_limit_s", "over this server's ceiling of 60"),
        ({"imagery": {"source": "stac", "stac_url": "http://evil.test"}}, "stac_url", "only"),
        ({"imagery": {"years": [1990]}}, "years", "greater than or equal to 2015"),
        ({"graph": {"windy_p_block": 2}}, "windy_p_block", "less than 1"),
        ({"graph": {"no_such": 1}}, "no_such", "Extra inputs are not permitted"),
        ({"seed": -1}, "seed", "greater than or equal to 0"),
    ],
)
def test_a_bad_study_is_refused_in_words(client, tokens, body, field, words):
    response = client.post("/v1/lake-studies", json=body, headers=auth(tokens, "planner"))
    assert response.status_code == 422, response.text
    assert words in response.text and field in response.text


def test_a_viewer_may_not_start_a_study(client, tokens):
    response = client.post("/v1/lake-studies", json={}, headers=auth(tokens, "viewer"))
    assert response.status_code == 403


def test_an_unknown_study_is_404(client, tokens):
    for path in ("", ".csv", ".png", "/lakes.geojson"):
        response = client.get(f"/v1/lake-studies/999{path}", headers=auth(tokens, "viewer"))
        assert response.status_code == 404 and "lake study 999 does not exist" in response.text


def test_a_study_killed_mid_way_resumes_without_redoing_a_lake(tmp_path):
    url = f"sqlite:///{tmp_path / 'voyageur.db'}"
    migrate(url)
    engine = make_engine(url)
    with session_scope(sessionmaker(engine)) as s:
        token = create_token(s, "test", "planner")
    headers = {"Authorization": f"Bearer {token}"}
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    server = start_server(tmp_path, port)

    def finished():
        with sessionmaker(engine)() as s:
            return list(s.execute(select(LakeStudyLake.lake_index, LakeStudyLake.id)))

    try:
        body = {"max_lakes": 4, "processes": 1, **SMALL}
        study = httpx.post(f"{base}/v1/lake-studies", json=body, headers=headers).json()
        deadline = time.monotonic() + 180
        while not finished() and time.monotonic() < deadline:
            time.sleep(0.2)
        os.killpg(server.pid, signal.SIGKILL)  # the server, its job and the lake's worker
        server.wait()
        before = dict(finished())
        assert 1 <= len(before) < 4, before
        server = start_server(tmp_path, port)
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            state = httpx.get(f"{base}/v1/lake-studies/{study['id']}", headers=headers).json()
            if state["job"]["status"] in {"succeeded", "failed"}:
                break
            time.sleep(0.5)
        assert state["job"]["status"] == "succeeded", state["job"]
        assert state["job"]["attempts"] == 2 and state["lakes_finished"] == 4
        after = dict(finished())
        # The lakes finished before the kill are the same rows: not redone.
        assert {i: after[i] for i in before} == before
        with sessionmaker(engine)() as s:
            assert s.scalar(select(func.count()).select_from(LakeStudyLake)) == 4
        assert state["job"]["result"]["lakes_resumed"] == len(before)
    finally:
        os.killpg(server.pid, signal.SIGKILL)
        server.wait()
        engine.dispose()


def test_a_stac_study_on_a_server_that_searches_no_stac_api_is_refused_in_words(
    database_url, tokens, tmp_path
):
    """VOYAGEUR_STAC_URLS=[] (a server that only reads local catalogues): a stac study
    without a stac_url used to raise IndexError (a 500)."""
    settings = Settings(
        database_url=database_url, data_dir=tmp_path, workers=0, stac_urls=[], job_poll_s=0.1
    )
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        response = c.post(
            "/v1/lake-studies",
            json={"imagery": {"source": "stac"}},
            headers=auth(tokens, "planner"),
        )
    assert response.status_code == 422, response.text
    assert "searches no STAC API" in response.text
    assert "VOYAGEUR_STAC_URLS" in response.text and "synthetic" in response.text
