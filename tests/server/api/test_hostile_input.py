"""Bodies and parameters an attacker or a careless client sends: each gets a 4xx naming what
is wrong, on SQLite and PostgreSQL, never a 5xx.

Each test here failed before its fix: a body nested 1000 deep was a 500 with a traceback on
every JSON route (before authentication); a latitude of 95 at `snap` a 500 from PROJ; a node
named `<b>a</b>` was stored; `{"learn": 0}` and `{"cost": true}` were taken as false and 1 m;
a NUL or a lone surrogate in a query string reached SQLite.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from tests.fixtures.databases import issue_tokens
from tests.fixtures.instances import reference_cases

pytestmark = pytest.mark.databases


@pytest.fixture(scope="module")
def tokens(database_url):
    return issue_tokens(database_url, "viewer", "planner", "operator", "admin", boat="ASV-9")


@pytest.fixture(scope="module")
def client(database_url, tmp_path_factory) -> Iterator[TestClient]:
    settings = Settings(
        database_url=database_url, data_dir=tmp_path_factory.mktemp("hostile"), workers=0
    )
    with TestClient(create_app(settings)) as c:
        yield c


def auth(tokens, role):
    return {"Authorization": f"Bearer {tokens[role]}"}


def _places(answer) -> list[str]:
    return [".".join(str(p) for p in e["loc"]) for e in answer.json()["detail"]]


def _deep(levels: int) -> bytes:
    return b'{"a":' * levels + b"1" + b"}" * levels


JSON_ROUTES = ["/v1/instances", "/v1/areas", "/v1/plan-jobs", "/v1/executions/1/states"]


@pytest.mark.parametrize("path", JSON_ROUTES)
@pytest.mark.parametrize("levels", [100, 1000, 100_000])
def test_deeply_nested_json_gets_422_before_authentication(client, path, levels):
    answer = client.post(path, content=_deep(levels), headers={"Content-Type": "application/json"})
    assert answer.status_code == 422, answer.text[:300]
    assert "deeper than 64" in answer.text


@pytest.mark.parametrize(
    ("point", "why"),
    [([7.05, 95.0], "less than or equal to 90"), ([200.0, 46.2], "less than or equal to 180")],
)
def test_coordinates_out_of_range_get_422_where_they_enter(client, tokens, point, why):
    """Latitude 95 at snap was a 500 from PROJ, longitude 200 was taken."""
    for path, body, place in [
        ("/v1/imagery-runs/1/snap", {"points": [[7.05, 46.2], point]}, "body.points.1"),
        ("/v1/missions", {"area_id": 1, "start": point, "targets": [[7.05, 46.2]]}, "body.start"),
    ]:
        answer = client.post(path, json=body, headers=auth(tokens, "planner"))
        assert answer.status_code == 422, (path, answer.text)
        assert any(p.startswith(place) for p in _places(answer)), (path, answer.text)
        assert why in answer.text


def _instance(**changes):
    document = dict(dict(reference_cases())["toy_one_shortcut"])
    return {**document, **changes}


def test_a_node_named_with_markup_is_refused(client, tokens):
    document = _instance()
    start = document["start"]
    hostile = "<b>a</b>"
    renamed = {
        **document,
        "nodes": [{**n, "id": hostile if n["id"] == start else n["id"]} for n in document["nodes"]],
        "edges": [
            {
                **e,
                "u": hostile if e["u"] == start else e["u"],
                "v": hostile if e["v"] == start else e["v"],
            }
            for e in document["edges"]
        ],
        "start": hostile,
    }
    answer = client.post("/v1/instances", json=renamed, headers=auth(tokens, "planner"))
    assert answer.status_code == 422, answer.text
    assert _places(answer) == ["body.nodes"]
    assert "'<b>a</b>' is not a name" in answer.text


@pytest.mark.parametrize(
    "body",
    [
        {"command": "add_target", "node": "<b>a</b>"},
        {"command": "mark_blocked", "edge": "<i>1</i>-2"},
    ],
)
def test_commands_name_nodes_and_edges_as_names(client, tokens, body):
    answer = client.post("/v1/executions/1/commands", json=body, headers=auth(tokens, "operator"))
    assert answer.status_code == 422, answer.text


def test_states_name_nodes_as_names(client, tokens):
    state = {"seq": 1, "time_utc": "2026-06-01T10:00:00Z", "lon": 7.0, "lat": 46.0}
    answer = client.post(
        "/v1/executions/1/states",
        json={"states": [{**state, "node": "<b>a</b>"}]},
        headers=auth(tokens, "boat"),
    )
    assert answer.status_code == 422, answer.text
    assert "states[0] names '<b>a</b>'" in answer.text


@pytest.mark.parametrize(
    ("path", "body", "place"),
    [
        ("/v1/missions/1/plan-jobs", {"learn": 0}, "body.learn"),
        ("/v1/plan-jobs", {"instance_id": 1, "time_limit_s": False}, "body.time_limit_s"),
        ("/v1/instances", _instance(edges=[{"u": 0, "v": 1, "cost": True}]), "body.edges.0.cost"),
        ("/v1/studies", {"processes": True}, "body.processes"),
    ],
)
def test_numbers_and_booleans_are_strict(client, tokens, path, body, place):
    """Pydantic's lax mode took 0 for false and true for 1."""
    answer = client.post(path, json=body, headers=auth(tokens, "planner"))
    assert answer.status_code == 422, answer.text
    assert place in _places(answer), answer.text


def test_integers_are_still_numbers_and_arrays_still_points(client, tokens):
    answer = client.post(
        "/v1/areas",
        json={"name": "Integers", "bbox": [7, 46, 7.5, 46.5]},
        headers=auth(tokens, "planner"),
    )
    assert answer.status_code == 201, answer.text
    made = client.post("/v1/instances", json=_instance(), headers=auth(tokens, "planner"))
    assert made.status_code == 201, made.text


@pytest.mark.parametrize("raw", ["bbox=%00", "bbox=7%00,46,8,47", "bbox=%ED%A0%80", "bbox=%FF"])
def test_a_nul_or_a_byte_that_is_not_utf8_in_a_query_string_gets_422(client, tokens, raw):
    answer = client.get(f"/v1/areas?{raw}", headers=auth(tokens, "viewer"))
    assert answer.status_code == 422, answer.text
    assert _places(answer) == ["query"]


def test_a_state_stream_page_past_the_seq_column_gets_422(client, tokens):
    answer = client.get(
        "/v1/executions/1/states", params={"after_seq": 2**63 + 1}, headers=auth(tokens, "viewer")
    )
    assert answer.status_code == 422, answer.text
