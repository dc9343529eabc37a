"""Dependencies every route shares: the request's session, the job queue, who is calling."""

import datetime as dt
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi import Path as PathParam
from fastapi.concurrency import run_in_threadpool
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session, sessionmaker

from server.api.security import TokenRefused, find_token, role_allows
from server.db.engine import session_scope
from server.db.models import Token, utcnow
from server.jobs.queue import JobQueue
from server.settings import Settings

__all__ = [
    "Admin",
    "Caller",
    "Credentials",
    "Operator",
    "Planner",
    "QueueDep",
    "RowId",
    "SessionDep",
    "SettingsDep",
    "TokenCache",
    "Viewer",
    "authorize",
    "bbox_query",
    "unprocessable",
]

bearer = HTTPBearer(auto_error=False)
MAX_ID = 2**63 - 1
RowId = Annotated[int, PathParam(ge=1, le=MAX_ID, description="a row id")]
Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]


@dataclass(frozen=True)
class Caller:
    """Who a verified token belongs to: a snapshot, safe to keep past its session."""

    name: str
    role: str
    boat: str | None
    expires_at: dt.datetime | None

    @classmethod
    def of(cls, token: Token) -> "Caller":
        return cls(token.name, token.role, token.boat, token.expires_at)


class TokenCache:
    """Verified tokens for a few seconds, so hot reads need no database round trip.

    A revoked token stops working within `ttl_s`; an expiring one at its expiry.
    """

    def __init__(self, ttl_s: float = 5.0) -> None:
        self.ttl_s = ttl_s
        self._entries: dict[str, tuple[float, Caller]] = {}
        self._lock = threading.Lock()

    def token(self, token: str) -> Caller | None:
        """Who the verified token belongs to, while it is cached."""
        with self._lock:
            found = self._entries.get(token)
        if found is None or found[0] < time.monotonic():
            return None
        return found[1]

    def put(self, token: str, row: Token) -> Caller:
        """Keep a verified token for `ttl_s`, and never past its own expiry."""
        caller = Caller.of(row)
        keep_s = self.ttl_s
        if caller.expires_at is not None:
            keep_s = min(keep_s, (caller.expires_at - utcnow()).total_seconds())
        with self._lock:
            if len(self._entries) > 10_000:
                self._entries.clear()
            self._entries[token] = (time.monotonic() + keep_s, caller)
        return caller


def get_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def get_session(request: Request) -> Iterator[Session]:
    """One session per request: committed on success, rolled back on error."""
    with session_scope(request.app.state.sessions) as session:
        yield session


def get_queue(request: Request) -> JobQueue:
    queue: JobQueue = request.app.state.queue
    return queue


SettingsDep = Annotated[Settings, Depends(get_settings)]
# scope="function": the commit happens when the route returns, before the response is sent, so
# a client that reads what it just wrote finds it.
SessionDep = Annotated[Session, Depends(get_session, scope="function")]
QueueDep = Annotated[JobQueue, Depends(get_queue)]


def _unauthorized(detail: str) -> HTTPException:
    return HTTPException(
        status.HTTP_401_UNAUTHORIZED, detail, headers={"WWW-Authenticate": "Bearer"}
    )


def _check_role(role: str, needed: str) -> None:
    if not role_allows(role, needed):
        raise HTTPException(
            status.HTTP_403_FORBIDDEN, f"this needs the {needed} role; the token is {role}"
        )


def principal(needed: str) -> Callable[..., Caller | None]:
    """A dependency: who is calling (None: anonymous on a public-read server), whose token
    must have the role `needed`."""

    def check(request: Request, session: SessionDep, credentials: Credentials) -> Caller | None:
        settings: Settings = request.app.state.settings
        if credentials is None:
            if needed == "viewer" and settings.public_read:
                return None
            raise _unauthorized("a bearer token is required (voyageur server token create)")
        cache: TokenCache = request.app.state.tokens
        caller = cache.token(credentials.credentials)
        if caller is None:
            try:
                caller = cache.put(
                    credentials.credentials, find_token(session, credentials.credentials)
                )
            except TokenRefused as exc:
                raise _unauthorized(str(exc)) from None
        _check_role(caller.role, needed)
        return caller

    return check


Viewer = Annotated[Caller | None, Depends(principal("viewer"))]
Planner = Annotated[Caller | None, Depends(principal("planner"))]
Operator = Annotated[Caller | None, Depends(principal("operator"))]
Admin = Annotated[Caller | None, Depends(principal("admin"))]


async def authorize(
    request: Request,
    credentials: HTTPAuthorizationCredentials | None,
    needed: str,
    token_text: str | None = None,
    allow_roles: tuple[str, ...] = (),
) -> tuple[str, str | None] | None:
    """The principal check for async routes (and WebSockets): cached, no thread hop when warm.

    Returns (role, boat) of the caller, or None for an anonymous public read.
    """
    settings: Settings = request.app.state.settings
    text = token_text or (credentials.credentials if credentials is not None else None)
    if text is None:
        if needed == "viewer" and settings.public_read:
            return None
        raise _unauthorized("a bearer token is required (voyageur server token create)")
    cache: TokenCache = request.app.state.tokens
    caller = cache.token(text)
    if caller is None:
        sessions: sessionmaker[Session] = request.app.state.sessions

        def lookup() -> Token:
            with session_scope(sessions) as session:
                return find_token(session, text)

        try:
            if request.scope["type"] == "websocket":  # streams share a few connections
                token = await request.app.state.stream_gate.run(lookup)
            else:
                token = await run_in_threadpool(lookup)
        except TokenRefused as exc:
            raise _unauthorized(str(exc)) from None
        caller = cache.put(text, token)
    if caller.role not in allow_roles:
        _check_role(caller.role, needed)
    return caller.role, caller.boat


def bbox_query(text: str | None) -> tuple[float, float, float, float] | None:
    """A `bbox` query parameter, "west,south,east,north" in degrees, or a 422 naming it."""
    if text is None:
        return None

    def refuse(message: str) -> HTTPException:
        return HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            [{"loc": ["query", "bbox"], "msg": message, "type": "value_error"}],
        )

    try:
        west, south, east, north = (float(v) for v in text.split(","))
    except ValueError:
        raise refuse("give bbox as west,south,east,north in degrees") from None
    if not (-180 <= west < east <= 180 and -90 <= south < north <= 90):
        raise refuse("bbox needs -180 <= west < east <= 180 and -90 <= south < north <= 90")
    return west, south, east, north


def unprocessable(field: str, message: str) -> HTTPException:
    """A 422 in FastAPI's own shape, naming the field."""
    return HTTPException(
        status.HTTP_422_UNPROCESSABLE_CONTENT,
        [{"loc": ["body", *field.split(".")], "msg": message, "type": "value_error"}],
    )
