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
