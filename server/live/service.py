"""Boats, executions, their states and operator commands in the database: what the live
routes and the Zenoh bridge ask of it. Nothing here knows HTTP: it raises the server's
domain errors (`NotFound`, `Forbidden`, `Conflict`), which the API answers as 404, 403, 409.

A boat resends states after a Wi-Fi drop, over REST and over Zenoh, so storing them is
idempotent: a `seq` already held is counted as a duplicate and left as it was.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from pydantic import ValidationError
from sqlalchemy import Text, cast, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from server.db.engine import session_scope
from server.db.models import (
    Boat,
    Execution,
    ExecutionCommand,
    ExecutionReplan,
    ExecutionStateRecord,
    Instance,
    LakeGraphRecord,
    Policy,
    utcnow,
)
from server.errors import Conflict, Forbidden, NotFound
from server.passages import record_observations
from shared.messages import ExecutionState
from shared.planning.policy import Policy as PcctpPolicy
from shared.planning.policy import policy_sha256

__all__ = [
    "add_boat",
    "add_command",
    "add_execution",
    "boat_name",
    "boat_named",
    "commands_after",
    "execution_exists",
    "executions",
    "json_array",
    "last_state",
    "package_documents",
    "policy_document",
    "read_states",
    "readable_execution",
    "replans",
    "store_states",
    "unknown_place",
]


def add_boat(session: Session, name: str) -> Boat:
    """Register a boat; `Conflict` if one has the name."""
    if boat_named(session, name) is not None:
        raise Conflict(f"boat {name!r} exists already")
    boat = Boat(name=name)
    session.add(boat)
    session.flush()
    return boat


def boat_named(session: Session, name: str) -> Boat | None:
    return session.scalar(select(Boat).where(Boat.name == name))


def add_execution(session: Session, boat: Boat, policy_id: int) -> Execution:
    """An active execution of a stored policy by a registered boat."""
    execution = Execution(
        boat_id=boat.id, policy_id=policy_id, status="active", started_at=utcnow()
    )
    session.add(execution)
    session.flush()
    return execution


def boat_name(session: Session, execution: Execution) -> str:
    """The name of the boat an execution is for ("" if the boat is gone)."""
    boat = session.get(Boat, execution.boat_id)
    return boat.name if boat is not None else ""


def execution_exists(session: Session, execution_id: int) -> bool:
    return session.get(Execution, execution_id) is not None


def readable_execution(session: Session, execution_id: int, boat_of_token: str | None) -> Execution:
    """The execution, if the caller may read it: anyone with read access (`boat_of_token`
    None), or its own boat (`Forbidden` for another's)."""
    execution = session.get(Execution, execution_id)
    if execution is None:
        raise NotFound(f"execution {execution_id} does not exist")
    if boat_of_token is not None:
        boat = session.get(Boat, execution.boat_id)
        if boat is None or boat.name != boat_of_token:
            raise Forbidden(f"this boat token is for {boat_of_token!r}")
    return execution


def last_state(session: Session, execution_id: int) -> dict[str, Any] | None:
    """The newest state an execution sent, if any."""
    state: dict[str, Any] | None = session.scalar(
        select(ExecutionStateRecord.state)
        .where(ExecutionStateRecord.execution_id == execution_id)
        .order_by(ExecutionStateRecord.seq.desc())
        .limit(1)
    )
    return state


def executions(session: Session, policy_id: int | None, limit: int) -> Sequence[Execution]:
    """Executions, newest first; of one policy when `policy_id` is given."""
    query = select(Execution).order_by(Execution.id.desc()).limit(limit)
    if policy_id is not None:
        query = query.where(Execution.policy_id == policy_id)
    return session.scalars(query).all()


def policy_document(session: Session, execution: Execution) -> dict[str, Any]:
    """The document of the policy an execution runs."""
    policy = session.get(Policy, execution.policy_id)
    assert policy is not None
    return policy.document


def package_documents(
    session: Session, execution: Execution
) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any] | None]:
    """What an execution's package is made of: its policy's and instance's documents, and the
    lake graph's GeoJSON when the instance came from one."""
    policy = session.get(Policy, execution.policy_id)
    assert policy is not None
    instance = session.get(Instance, policy.instance_id)
    assert instance is not None
    graph = session.scalar(
        select(LakeGraphRecord).where(LakeGraphRecord.instance_id == policy.instance_id)
    )
    return policy.document, instance.document, graph.geojson if graph is not None else None


def add_command(
    session: Session,
    execution_id: int,
    command: str,
    edge: str | None,
    issued_by: str,
    node: str | None = None,
) -> tuple[ExecutionCommand, str | None]:
    """Store an operator command for an active execution: the row and the boat's name.
    `NotFound` for no such execution, `Conflict` for one that is over."""
    execution = session.get(Execution, execution_id)
    if execution is None:
        raise NotFound(f"execution {execution_id} does not exist")
    if execution.status != "active":
        raise Conflict(f"execution {execution_id} is {execution.status}")
    row = ExecutionCommand(
        execution_id=execution_id, command=command, edge=edge, node=node, issued_by=issued_by
    )
    session.add(row)
    session.flush()
    boat = session.get(Boat, execution.boat_id)
    return row, boat.name if boat is not None else None


def unknown_place(
    session: Session, execution: Execution, node: str | None, edge: str | None
) -> tuple[str, str] | None:
    """(field, why) when a command names a node or an edge its execution's lake graph does
    not have: the boat would drop it without a word."""
    _policy, instance, _graph = package_documents(session, execution)
    nodes = [str(n["id"]) for n in instance.get("nodes", [])]
    if node is not None and node not in nodes:
        shown = ", ".join(nodes[:20]) + (" ..." if len(nodes) > 20 else "")
        return "node", f"node {node!r} is not in this execution's lake graph (its nodes: {shown})"
    if edge is not None:
        u, _, v = edge.partition("-")
        pairs = {frozenset((str(e["u"]), str(e["v"]))) for e in instance.get("edges", [])}
        if frozenset((u, v)) not in pairs:
            return "edge", f"edge {edge!r} is not in this execution's lake graph"
    return None


def commands_after(
    session: Session, execution_id: int, after_id: int
) -> Sequence[ExecutionCommand]:
    """An execution's commands after `after_id`, oldest first."""
    return session.scalars(
        select(ExecutionCommand)
        .where(ExecutionCommand.execution_id == execution_id, ExecutionCommand.id > after_id)
        .order_by(ExecutionCommand.id)
    ).all()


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
    if fresh:
        _record_passages(sessions, execution_id, list(fresh.values()))
    return {"stored": len(fresh), "duplicates": len(states) - len(fresh)}


def _record_passages(
    sessions: sessionmaker[Session], execution_id: int, states: list[ExecutionState]
) -> None:
    """What the states decided of the passages, in a transaction of its own after the states
    are safe: a concurrent request that stored the same observation first wins, and the
    states are never lost for it."""
    try:
        with session_scope(sessions) as session:
            execution = session.get(Execution, execution_id)
            assert execution is not None
            record_observations(session, execution, states)
    except IntegrityError:
        pass  # the same passage's observation, stored by a concurrent resend
    try:
        with session_scope(sessions) as session:
            _record_replans(session, execution_id, states)
    except IntegrityError:
        pass  # the same replan, stored by a concurrent resend


def _record_replans(session: Session, execution_id: int, states: list[ExecutionState]) -> None:
    """Each replan on board whose tree a state carries, once."""
    carried = {s.replan.number: s.replan for s in states if s.replan and s.replan.policy}
    if not carried:
        return
    known = set(
        session.scalars(
            select(ExecutionReplan.number).where(ExecutionReplan.execution_id == execution_id)
        )
    )
    for number, report in sorted(carried.items()):
        if number in known or report.policy_sha256 is None or report.policy is None:
            continue
        try:
            tree = PcctpPolicy.model_validate(report.policy)
        except ValidationError:
            continue  # not a policy: nothing to draw (the state itself is kept)
        if policy_sha256(tree) != report.policy_sha256:
            continue
        session.add(
            ExecutionReplan(
                execution_id=execution_id,
                number=number,
                policy_sha256=report.policy_sha256,
                reason=report.reason,
                node=report.node,
                status=report.status,
                expected_cost_m=report.expected_cost_m,
                dropped_targets=report.dropped_targets,
                document=report.policy,
            )
        )


def replans(session: Session, execution_id: int) -> Sequence[ExecutionReplan]:
    """The execution's replans on board, oldest first."""
    return session.scalars(
        select(ExecutionReplan)
        .where(ExecutionReplan.execution_id == execution_id)
        .order_by(ExecutionReplan.number)
    ).all()


def read_states(
    session: Session, execution_id: int, after_seq: int, limit: int = 1000
) -> list[tuple[int, str]]:
    """The states after `after_seq`, oldest first, at most `limit`: (seq, the state's JSON as
    stored), so a page of a long history is sent on without being decoded and encoded again."""
    rows = session.execute(
        select(ExecutionStateRecord.seq, cast(ExecutionStateRecord.state, Text))
        .where(
            ExecutionStateRecord.execution_id == execution_id, ExecutionStateRecord.seq > after_seq
        )
        .order_by(ExecutionStateRecord.seq)
        .limit(limit)
    )
    return [(int(seq), text) for seq, text in rows]


def json_array(texts: Sequence[str]) -> bytes:
    """JSON texts as one JSON array."""
    return ("[" + ",".join(texts) + "]").encode()
