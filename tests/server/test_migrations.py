"""The migrations build exactly the schema the models describe, on SQLite and PostgreSQL."""

from __future__ import annotations

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext

from server.db.engine import make_engine, migrate
from server.db.models import Base

pytestmark = pytest.mark.databases  # what differs between the two: on both


def test_migrating_to_head_gives_the_models_schema(database_url):
    migrate(database_url)
    engine = make_engine(database_url)
    with engine.connect() as connection:
        differences = compare_metadata(MigrationContext.configure(connection), Base.metadata)
    engine.dispose()
    assert differences == [], "a model changed without a migration: alembic revision --autogenerate"


def _migrate_in_a_process(url: str) -> str:
    try:
        migrate(url)
    except Exception as exc:  # reported, not raised: the parent counts the failures
        return f"{type(exc).__name__}: {exc}"
    return "ok"


def test_processes_migrating_a_fresh_database_at_once_all_succeed(tmp_path, request):
    """`voyageur server serve --processes 2` on a fresh database: each worker migrates at start."""
    import multiprocessing as mp

    from tests.fixtures.databases import pg_database

    urls = [f"sqlite:///{tmp_path / 'fresh.db'}"]
    pg = pg_database()
    urls.append(next(pg))
    request.addfinalizer(lambda: next(pg, None))
    with mp.get_context("spawn").Pool(4) as pool:
        for url in urls:
            outcomes = pool.map(_migrate_in_a_process, [url] * 4)
            assert outcomes == ["ok"] * 4, outcomes
