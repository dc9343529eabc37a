"""Alembic environment: the URL comes from the caller (server.db.engine.migrate) or
VOYAGEUR_DATABASE_URL; the metadata from the models."""

from __future__ import annotations

from alembic import context

from server.db.engine import make_engine
from server.db.models import Base
from server.settings import Settings

config = context.config
url = config.get_main_option("sqlalchemy.url") or Settings().resolved_database_url


def run_migrations() -> None:
    engine = make_engine(url)
    with engine.connect() as connection:
        context.configure(
            connection=connection,
            target_metadata=Base.metadata,
            render_as_batch=connection.dialect.name == "sqlite",
        )
        with context.begin_transaction():
            context.run_migrations()
    engine.dispose()


run_migrations()
