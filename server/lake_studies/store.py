"""A lake study in the database: each finished lake is written in its own transaction, with
the instance, lake graph and policy of each of its target sets, so the web map opens them and
an interrupted study resumes without redoing it."""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from server.db.models import Instance, LakeGraphRecord, LakeStudyLake, Policy

__all__ = ["done_indices", "lake_record", "read_lakes", "record_lake"]

DETAILS = ("bbox", "water_bounds", "scenes_used", "passages", "sure_water_km2", "traceback")


def done_indices(session: Session, study_id: int) -> set[int]:
    query = select(LakeStudyLake.lake_index).where(LakeStudyLake.study_id == study_id)
    return set(session.scalars(query))


def _store_set(s: Session, lake: dict[str, Any], entry: dict[str, Any]) -> dict[str, Any]:
    stored = entry.pop("stored")
    document = stored["document"]
    instance = Instance.of_document(
        document, f"{lake['name']}, set {entry['set'] + 1} ({entry['targets']} targets)"
    )
    s.add(instance)
    s.flush()
    graph = LakeGraphRecord(
        instance_id=instance.id,
        geojson=stored["geojson"],
        bounds=lake.get("water_bounds") or lake["bbox"],
        folder=lake["folder"],  # the lake's water raster and overlays, as a lake job's
        summary={k: entry[k] for k in ("nodes", "edges", "pinch_edges", "windy_edges")},
    )
    policy = Policy(
        instance_id=instance.id,
        status=entry["solver_status"],
        expected_cost=entry["pcctp_cost_m"],
        lower_bound=float(stored["lower_bound"] or entry["pcctp_cost_m"]),
        document=stored["policy"],
        statistics=stored["statistics"],
    )
    s.add_all([graph, policy])
    s.flush()
    return {**entry, "instance_id": instance.id, "graph_id": graph.id, "policy_id": policy.id}


def record_lake(sessions: sessionmaker[Session], study_id: int, lake: dict[str, Any]) -> bool:
    """Write one finished lake; False when it was already written (by an earlier attempt)."""
    try:
        with sessions.begin() as s:
            if lake["index"] in done_indices(s, study_id):
                return False
            sets = [
                _store_set(s, lake, dict(e)) if e.get("status") == "ok" else e
                for e in lake.get("sets", [])
            ]
            s.add(
                LakeStudyLake(
                    study_id=study_id,
                    lake_index=lake["index"],
                    name=lake["name"][:200],
                    status=lake["status"],
                    reason=lake.get("reason"),
                    outline=lake["outline"],
                    sets=sets,
                    details={k: lake[k] for k in DETAILS if k in lake},
                    seconds=float(lake.get("seconds", 0.0)),
                )
            )
    except IntegrityError:  # another attempt wrote it between our check and our commit
        return False
    return True


def lake_record(row: LakeStudyLake) -> dict[str, Any]:
    """A stored lake as `server.lake_studies.results` reads lakes."""
    return {
        "index": row.lake_index,
        "name": row.name,
        "status": row.status,
        "reason": row.reason,
        "outline": row.outline,
        "sets": row.sets,
        "seconds": row.seconds,
        **row.details,
    }


def read_lakes(session: Session, study_id: int) -> list[dict[str, Any]]:
    query = (
        select(LakeStudyLake)
        .where(LakeStudyLake.study_id == study_id)
        .order_by(LakeStudyLake.lake_index)
    )
    return [lake_record(row) for row in session.scalars(query)]
