"""An execution's states in the database: stored once per `seq`, read back in order.

A boat resends states after a Wi-Fi drop, over REST and over Zenoh, so storing is
idempotent: a `seq` already held is counted as a duplicate and left as it was.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from server.db.engine import session_scope
from server.db.models import Boat, Execution, ExecutionStateRecord
from server.errors import Forbidden, NotFound
from shared.messages import ExecutionState

__all__ = ["read_states", "store_states"]


def store_states(
    sessions: sessionmaker[Session],
    execution_id: int,
    boat_of_token: str | None,
    states: list[ExecutionState],
) -> dict[str, int]:
    """Store new states of an execution; those already stored (same seq) are ignored.

    `boat_of_token`, when given, must be the execution's boat (`Forbidden` otherwise)."""
    with session_scope(sessions) as session:
        execution = session.get(Execution, execution_id)
        if execution is None:
            raise NotFound(f"execution {execution_id} does not exist")
        boat = session.get(Boat, execution.boat_id)
        if boat_of_token is not None and (boat is None or boat.name != boat_of_token):
            raise Forbidden(f"this boat token may only post for {boat_of_token!r}")
        known = set(
            session.scalars(
                select(ExecutionStateRecord.seq).where(
                    ExecutionStateRecord.execution_id == execution_id,
                    ExecutionStateRecord.seq.in_([s.seq for s in states]),
                )
            )
        )
        fresh = {s.seq: s for s in states if s.seq not in known}
        for state in fresh.values():
            session.add(
                ExecutionStateRecord(
                    execution_id=execution_id, seq=state.seq, state=state.model_dump(mode="json")
                )
            )
        try:
            session.flush()
        except IntegrityError:  # a concurrent resend of the same seq: already stored
            session.rollback()
            return {"stored": 0, "duplicates": len(states)}
    return {"stored": len(fresh), "duplicates": len(states) - len(fresh)}


def read_states(
    session: Session, execution_id: int, after_seq: int, limit: int = 1000
) -> list[dict[str, Any]]:
    """The states after `after_seq`, oldest first, at most `limit`."""
    rows = session.scalars(
        select(ExecutionStateRecord)
        .where(
            ExecutionStateRecord.execution_id == execution_id, ExecutionStateRecord.seq > after_seq
        )
        .order_by(ExecutionStateRecord.seq)
        .limit(limit)
    )
    return [r.state for r in rows]
