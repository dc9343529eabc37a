"""API tokens: random strings shown once, stored as SHA-256, each with a role."""

from __future__ import annotations

import hashlib
import secrets
from typing import Literal

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.db.models import Token

__all__ = ["ROLES", "Role", "create_token", "find_token", "hash_token", "role_allows"]

Role = Literal["viewer", "planner", "operator", "admin", "boat"]
ROLES: tuple[str, ...] = ("viewer", "planner", "operator", "admin", "boat")
_RANK = {"viewer": 0, "planner": 1, "operator": 2, "admin": 3}


def hash_token(token: str) -> str:
    # Tokens carry 256 random bits, so a plain digest is enough (no password stretching).
    return hashlib.sha256(token.encode()).hexdigest()


def create_token(session: Session, name: str, role: str, boat: str | None = None) -> str:
    if role not in ROLES:
        raise ValueError(f"role {role!r}: choose one of {', '.join(ROLES)}")
    if role == "boat" and not boat:
        raise ValueError("a boat token needs --boat NAME: it may only post that boat's state")
    token = "vy_" + secrets.token_urlsafe(32)
    session.add(Token(name=name, role=role, token_hash=hash_token(token), boat=boat))
    session.flush()
    return token


def find_token(session: Session, token: str) -> Token | None:
    found = session.scalar(select(Token).where(Token.token_hash == hash_token(token)))
    if found is None or found.revoked_at is not None:
        return None
    return found


def role_allows(role: str, needed: str) -> bool:
    """Roles are ordered viewer < planner < operator < admin; boat tokens stand apart."""
    if role == "boat" or needed == "boat":
        return role == needed
    return _RANK[role] >= _RANK[needed]
