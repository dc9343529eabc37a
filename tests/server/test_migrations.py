"""The migrations build exactly the schema the models describe, on SQLite and PostgreSQL."""

from __future__ import annotations

from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext

from server.db.engine import make_engine, migrate
from server.db.models import Base
from tests.fixtures.databases import database_url  # noqa: F401  (fixture)


def test_migrating_to_head_gives_the_models_schema(database_url):  # noqa: F811
    migrate(database_url)
    engine = make_engine(database_url)
    with engine.connect() as connection:
        differences = compare_metadata(MigrationContext.configure(connection), Base.metadata)
    engine.dispose()
    assert differences == [], "a model changed without a migration: alembic revision --autogenerate"
