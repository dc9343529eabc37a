"""API tokens: random strings shown once, stored as SHA-256, each with a role."""

from __future__ import annotations

import datetime as dt
import hashlib
import re
import secrets
from collections.abc import Mapping
from typing import Literal, NamedTuple

from pydantic import TypeAdapter, ValidationError
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from server.db.engine import make_engine, migrate, session_scope
from server.db.models import Token, utcnow

__all__ = [
    "ROLES",
    "Role",
    "TokenRefused",
    "TokenSpec",
    "create_token",
    "find_token",
    "hash_token",
    "issue_tokens",
    "parse_lifetime",
    "role_allows",
]

Role = Literal["viewer", "planner", "operator", "admin", "boat"]
ROLES: tuple[str, ...] = ("viewer", "planner", "operator", "admin", "boat")
_RANK = {"viewer": 0, "planner": 1, "operator": 2, "admin": 3}


def hash_token(token: str) -> str:
    # Tokens carry 256 random bits, so a plain digest is enough (no password stretching).
    return hashlib.sha256(token.encode()).hexdigest()


class TokenRefused(ValueError):
    """Why a token is not taken, in words for the caller."""


_LIFETIME = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*([smhdw])\s*$")
_UNIT_S = {"s": 1, "m": 60, "h": 3600, "d": 86400, "w": 7 * 86400}


def parse_lifetime(text: str) -> dt.timedelta:
    """`30d`, `12h`, `90m`, `2w`, `45s`, or an ISO 8601 duration (`P30D`, `PT12H`)."""
    found = _LIFETIME.match(text)
    try:
        lifetime = (
            dt.timedelta(seconds=float(found[1]) * _UNIT_S[found[2]])
            if found
            else TypeAdapter(dt.timedelta).validate_python(text.strip())
        )
    except (ValidationError, OverflowError):
        lifetime = dt.timedelta(0)
    if lifetime <= dt.timedelta(0):
        raise ValueError(
            f"--expires {text!r}: give a positive lifetime such as 30d, 12h, 90m or P30D"
        )
    return lifetime


def create_token(
    session: Session,
    name: str,
    role: str,
    boat: str | None = None,
    expires_at: dt.datetime | None = None,
) -> str:
    if role not in ROLES:
        raise ValueError(f"role {role!r}: choose one of {', '.join(ROLES)}")
    if role == "boat" and not boat:
        raise ValueError("a boat token needs --boat NAME: it may only post that boat's state")
    token = "vy_" + secrets.token_urlsafe(32)
    session.add(
        Token(name=name, role=role, token_hash=hash_token(token), boat=boat, expires_at=expires_at)
    )
    session.flush()
    return token


def find_token(session: Session, token: str) -> Token:
    """The live token, or `TokenRefused` saying why not (unknown, revoked, expired)."""
    found = session.scalar(select(Token).where(Token.token_hash == hash_token(token)))
    if found is None:
        raise TokenRefused("unknown token (voyageur server token create)")
    if found.revoked_at is not None:
        raise TokenRefused(f"token {found.name!r} was revoked")
    if found.expires_at is not None and found.expires_at <= utcnow():
        raise TokenRefused(
            f"token {found.name!r} expired at {found.expires_at.isoformat(timespec='seconds')}; "
            "ask for a new one"
        )
    return found


def role_allows(role: str, needed: str) -> bool:
    """Roles are ordered viewer < planner < operator < admin; boat tokens stand apart."""
    if role == "boat" or needed == "boat":
        return role == needed
    return _RANK[role] >= _RANK[needed]


class TokenSpec(NamedTuple):
    """A token to issue: its name, its role, and for a boat token its boat."""

    name: str
    role: str
    boat: str | None = None


def issue_tokens(url: str, wanted: Mapping[str, TokenSpec]) -> dict[str, str]:
    """Migrate the database at `url` and create each wanted token in one transaction; the
    tokens under the same keys (shown this once: only their hashes are stored)."""
    migrate(url)
    engine = make_engine(url)
    try:
        with session_scope(sessionmaker(engine)) as s:
            return {key: create_token(s, *spec) for key, spec in wanted.items()}
    finally:
        engine.dispose()
