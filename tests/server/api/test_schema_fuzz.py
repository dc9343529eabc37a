"""Schemathesis against the OpenAPI schema with every check: no server error, every status,
content type and body as documented, invalid input refused, Allow headers right.

All but one: positive data acceptance, because a schema-valid body may name rows that do
not exist (`policy_id: 9223372036854775999`), and its 422 is the right answer."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings
from schemathesis.specs.openapi.checks import positive_data_acceptance
from sqlalchemy.orm import sessionmaker

from server.api.security import create_token
from server.app import create_app
from server.db.engine import make_engine, migrate, session_scope
from server.settings import Settings

# The schema is read when tests are collected, so the app is made at import; its database
# lives in a temporary folder and its lifespan is held by the fixture below.
URL = f"sqlite:///{Path(tempfile.mkdtemp(prefix='voyageur-fuzz-')) / 'fuzz.db'}"
APP = create_app(Settings(database_url=URL, workers=0))
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@pytest.fixture(scope="module")
def admin_token():
    migrate(URL)
    engine = make_engine(URL)
    with session_scope(sessionmaker(engine)) as s:
        token = create_token(s, "fuzz", "admin")
    engine.dispose()
    with TestClient(APP):  # the lifespan: sessions and the job queue
        yield token


@schema.parametrize()
@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
def test_every_answer_is_as_documented(case, admin_token):
    case.call_and_validate(
        headers={"Authorization": f"Bearer {admin_token}"},
        excluded_checks=[positive_data_acceptance],
    )


# The cases that once gave a 500 or were taken: every operation of the schema gets each.
HOSTILE_BODIES = {
    "nested 1000 deep": b'{"a":' * 1000 + b"1" + b"}" * 1000,
    "a number where a boolean goes": b'{"learn": 0, "public": 0}',
    "false where a number goes": b'{"time_limit_s": false, "instance_id": true}',
    "a latitude of 95": b'{"points": [[7.0, 95.0]], "start": [7.0, 95.0], "targets": [[7, 95]]}',
    "a node named with markup": b'{"command": "add_target", "node": "<b>a</b>"}',
}
HOSTILE_QUERIES = ["%00", "%ED%A0%80", "%FF"]


def _operations() -> list[tuple[str, str]]:
    paths = APP.openapi()["paths"]
    return [(method.upper(), path) for path, ops in paths.items() for method in ops]


def _concrete(path: str) -> str:
    """A path with each parameter filled: a row id past the id column, or a name."""
    parts = [
        str(2**63 + 1) if p.startswith("{") and "id" in p else "x" if p.startswith("{") else p
        for p in path.split("/")
    ]
    return "/".join(parts)


def test_no_operation_answers_a_hostile_case_with_a_server_error(admin_token):
    client = TestClient(APP)
    headers = {"Authorization": f"Bearer {admin_token}", "Content-Type": "application/json"}
    errors = []
    for method, path in _operations():
        url = _concrete(path)
        cases: list[tuple[str, bytes | None, str]] = [
            (name, body, "") for name, body in HOSTILE_BODIES.items()
        ]
        cases += [(f"query {q}", None, f"?q={q}") for q in HOSTILE_QUERIES]
        for name, body, query in cases:
            if body is not None and method not in {"POST", "PUT", "PATCH"}:
                continue
            answer = client.request(method, url + query, content=body, headers=headers)
            if answer.status_code >= 500:
                errors.append(f"{method} {path} with {name}: {answer.status_code}")
    assert errors == []
