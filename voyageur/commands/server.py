"""`voyageur server`: run the mission server (API, job workers, web map), manage API tokens."""

from __future__ import annotations

import json
import os
from typing import TYPE_CHECKING, Annotated

import typer

from shared.errors import VoyageurError
from voyageur.console import command_group

if TYPE_CHECKING:
    from sqlalchemy import Engine
    from sqlalchemy.orm import Session, sessionmaker

__all__ = ["app"]

app = command_group("The mission server: serve the API and web map, API tokens.")
token_app = command_group("API tokens (stored hashed; shown once).")
app.add_typer(token_app, name="token")


@token_app.command("create")
def token_create(
    name: Annotated[str, typer.Option(help="Who or what the token is for.")],
    role: Annotated[str, typer.Option(help="viewer, planner, operator, admin or boat.")],
    boat: Annotated[str | None, typer.Option(help="The boat a boat token may post for.")] = None,
    expires: Annotated[
        str | None,
        typer.Option(help="Lifetime: 30d, 12h, 90m, 2w or ISO 8601 (P30D); none: never."),
    ] = None,
) -> None:
    """Create a token and print it once."""
    from server.api.security import create_token, parse_lifetime
    from server.db.engine import session_scope
    from server.db.models import utcnow

    try:
        expires_at = (
            None if expires is None else (utcnow() + parse_lifetime(expires)).replace(microsecond=0)
        )
    except ValueError as exc:
        raise VoyageurError(str(exc)) from None
    engine, sessions = _sessions()
    try:
        with session_scope(sessions) as session:
            token = create_token(session, name, role, boat, expires_at)
    except ValueError as exc:
        raise VoyageurError(str(exc)) from None
    finally:
        engine.dispose()
    typer.echo(
        json.dumps(
            {
                "name": name,
                "role": role,
                "boat": boat,
                "expires_at": expires_at.isoformat(timespec="seconds") if expires_at else None,
                "token": token,
            }
        )
    )


def _sessions() -> tuple[Engine, sessionmaker[Session]]:
    """The configured database, migrated to head."""
    from sqlalchemy.orm import sessionmaker

    from server.db.engine import make_engine, migrate
    from server.settings import Settings

    url = Settings().resolved_database_url
    migrate(url)
    engine = make_engine(url)
    return engine, sessionmaker(engine)


@token_app.command("list")
def token_list() -> None:
    """Tokens by name, role and state (never the token itself: only its hash is stored)."""
    from sqlalchemy import select

    from server.db.engine import session_scope
    from server.db.models import Token

    engine, sessions = _sessions()
    try:
        with session_scope(sessions) as session:
            rows = [
                {
                    "id": t.id,
                    "name": t.name,
                    "role": t.role,
                    "boat": t.boat,
                    "created_at": t.created_at.isoformat(),
                    "revoked_at": t.revoked_at.isoformat() if t.revoked_at else None,
                    "expires_at": t.expires_at.isoformat() if t.expires_at else None,
                }
                for t in session.scalars(select(Token).order_by(Token.id))
            ]
    finally:
        engine.dispose()
    typer.echo(json.dumps(rows))


@token_app.command("revoke")
def token_revoke(
    name: Annotated[str, typer.Option(help="Revoke every live token of this name.")],
) -> None:
    """Revoke tokens; a server that cached one stops taking it within 5 seconds."""
    from sqlalchemy import select

    from server.db.engine import session_scope
    from server.db.models import Token, utcnow

    engine, sessions = _sessions()
    try:
        with session_scope(sessions) as session:
            live = list(
                session.scalars(select(Token).where(Token.name == name, Token.revoked_at.is_(None)))
            )
            if not live:
                raise VoyageurError(f"no live token named {name!r} (voyageur server token list)")
            for token in live:
                token.revoked_at = utcnow()
    finally:
        engine.dispose()
    typer.echo(json.dumps({"revoked": len(live), "name": name}))


@app.command("serve")
def serve(
    ctx: typer.Context,
    host: Annotated[str, typer.Option(help="Interface to listen on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=1, max=65535)] = 8000,
    jobs: Annotated[
        int | None, typer.Option(min=0, help="Jobs run at once, each in its own process.")
    ] = None,
    public_read: Annotated[bool, typer.Option(help="Allow reads without a token.")] = False,
    dask_scheduler: Annotated[
        str | None, typer.Option(help="Run jobs on a Dask cluster: tcp://HOST:PORT.")
    ] = None,
    api_processes: Annotated[
        int,
        typer.Option(min=1, max=32, help="Server processes (each also runs its job workers)."),
    ] = 1,
) -> None:
    """Run the mission-planning server (API, job workers) on the embedded default database."""
    import uvicorn

    from server.app import create_app
    from server.settings import Settings

    overrides: dict[str, object] = {}
    if jobs is not None:
        overrides["workers"] = jobs
    if public_read:
        overrides["public_read"] = True
    if dask_scheduler:
        overrides["dask_scheduler"] = dask_scheduler
    settings = Settings(**overrides)  # type: ignore[arg-type]
    log_level = ctx.find_root().params.get("log_level", "info")
    if api_processes == 1:
        uvicorn.run(create_app(settings), host=host, port=port, log_level=log_level)
        return
    # Migrate once, here, before the workers start (each then finds the schema at head).
    from server.db.engine import migrate

    migrate(settings.resolved_database_url)
    # Several processes import the app anew: the options travel as environment variables.
    for key, value in overrides.items():
        os.environ[f"VOYAGEUR_{key.upper()}"] = str(value)
    uvicorn.run(
        "server.app:create_app",
        factory=True,
        host=host,
        port=port,
        workers=api_processes,
        log_level=log_level,
    )
