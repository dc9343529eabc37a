"""Engines and sessions for SQLite (embedded default) and PostgreSQL, migrated with Alembic."""

from __future__ import annotations

import fcntl
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from alembic import command
from alembic.config import Config
from sqlalchemy import Engine, create_engine, event, text
from sqlalchemy.orm import Session, sessionmaker
from sqlalchemy.pool import NullPool

__all__ = ["make_engine", "migrate", "session_scope"]

MIGRATIONS = Path(__file__).resolve().parents[2] / "migrations"


def _sqlite_file(url: str) -> Path | None:
    """The database file of a SQLite URL; None for in-memory SQLite or another database."""
    if not url.startswith("sqlite"):
        return None
    path = url.split("///", 1)[-1]
    return Path(path) if path and path != ":memory:" else None


POOL_TIMEOUT_S = 10.0
"""The longest a thread waits for a pooled connection. The API never should (its admission
control and the pool are sized together); a wait this long is a defect, and says so."""


def make_engine(url: str, connections: int | None = None) -> Engine:
    """An engine; SQLite gets WAL, foreign keys and a busy timeout so workers can share it.

    `connections`: the pool's size, for a process that knows how many it runs at once (the
    API: `Settings.database_connections`); SQLAlchemy's default (5, overflow 10) otherwise."""
    pool: dict[str, Any] = {}
    if connections is not None:
        pool = {"pool_size": connections, "max_overflow": 0, "pool_timeout": POOL_TIMEOUT_S}
    if url.startswith("sqlite"):
        path = _sqlite_file(url)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
        else:
            pool = {}  # in-memory SQLite: one connection, a pool of its own kind
        engine = create_engine(
            url, connect_args={"timeout": 30, "check_same_thread": False}, **pool
        )

        @event.listens_for(engine, "connect")
        def _pragmas(dbapi_connection: Any, _record: Any) -> None:
            cursor = dbapi_connection.cursor()
            cursor.execute("PRAGMA journal_mode=WAL")
            cursor.execute("PRAGMA foreign_keys=ON")
            cursor.execute("PRAGMA busy_timeout=30000")
            cursor.close()

        return engine
    return create_engine(url, pool_pre_ping=True, **pool)


# Any constant shared by every Voyageur process: the advisory lock's key on PostgreSQL.
_PG_MIGRATION_LOCK = 0x766F7961  # "voya"


@contextmanager
def _migration_lock(url: str) -> Iterator[None]:
    """One migrator at a time: server processes starting together, a CLI beside a server.

    SQLite: an exclusive lock on a file beside the database; PostgreSQL: an advisory lock.
    """
    if url.startswith("sqlite"):
        path = _sqlite_file(url)
        if path is None:
            yield
            return
        lock = path.with_name(path.name + ".migrate-lock")
        lock.parent.mkdir(parents=True, exist_ok=True)
        with lock.open("a") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(handle, fcntl.LOCK_UN)
        return
    engine = create_engine(url, poolclass=NullPool)
    try:
        with engine.connect() as connection:
            connection.execute(text("SELECT pg_advisory_lock(:key)"), {"key": _PG_MIGRATION_LOCK})
            try:
                yield
            finally:
                connection.execute(
                    text("SELECT pg_advisory_unlock(:key)"), {"key": _PG_MIGRATION_LOCK}
                )
                connection.commit()
    finally:
        engine.dispose()


def migrate(url: str) -> None:
    """Bring the database at `url` to the newest schema (`alembic upgrade head`), one
    process at a time: the second to come finds it migrated."""
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    config.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    with _migration_lock(url):
        command.upgrade(config, "head")


@contextmanager
def session_scope(factory: sessionmaker[Session]) -> Iterator[Session]:
    """One unit of work: commit on success, roll back on error."""
    session = factory()
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()
