"""Instances and policies in the database: what the planning routes ask of it. Nothing here
knows HTTP; a missing row is `NotFound` (the API answers 404)."""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.db.models import Instance, LakeGraphRecord, Policy
from server.errors import NotFound

__all__ = ["add_instance", "graph_of", "instance", "instance_exists", "policy", "policy_sources"]


def add_instance(
    session: Session, name: str, document: dict[str, Any], targets: int, edges: int
) -> Instance:
    row = Instance(name=name, document=document, targets=targets, stochastic_edges=edges)
    session.add(row)
    session.flush()
    return row


def instance(session: Session, instance_id: int) -> Instance:
    row = session.get(Instance, instance_id)
    if row is None:
        raise NotFound(f"instance {instance_id} does not exist")
    return row


def instance_exists(session: Session, instance_id: int) -> bool:
    return session.get(Instance, instance_id) is not None


def policy(session: Session, policy_id: int) -> Policy:
    row = session.get(Policy, policy_id)
    if row is None:
        raise NotFound(f"policy {policy_id} does not exist")
    return row


def graph_of(session: Session, instance_id: int) -> LakeGraphRecord | None:
    """The lake graph an instance was built from, if it was."""
    return session.scalar(select(LakeGraphRecord).where(LakeGraphRecord.instance_id == instance_id))


def policy_sources(
    session: Session, policy_id: int
) -> tuple[Policy, Instance, LakeGraphRecord | None]:
    """A policy, the instance it was solved on and the lake graph that instance came from."""
    row = policy(session, policy_id)
    return row, instance(session, row.instance_id), graph_of(session, row.instance_id)
