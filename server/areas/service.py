"""Areas, their imagery runs and missions in the database: what the routes ask of it.

Functions take the request's session and raise the server's domain errors (`NotFound`,
`Conflict`), which the API answers as 404 and 409; nothing here knows HTTP.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeVar

from shapely.geometry import mapping
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from server.db.models import Area, Base, ImageryRun, LakeGraphRecord, Mission, Policy
from server.errors import Conflict, NotFound

__all__ = [
    "add_area",
    "delete_area",
    "find_areas",
    "found",
    "imagery_runs",
    "mission_plans",
    "missions",
    "newest_run",
]

M = TypeVar("M", bound=Base)


def found(session: Session, model: type[M], row_id: int, what: str) -> M:
    """The row `row_id` of `model`; `NotFound` naming `what` when there is none."""
    row = session.get(model, row_id)
    if row is None:
        raise NotFound(f"{what} {row_id} does not exist")
    return row


def add_area(session: Session, name: str, description: str, geometry: Any) -> Area:
    """A new area with its outline (a shapely polygon); `Conflict` if the name is taken, also
    by a request that took it a moment ago."""
    taken = Conflict(f"an area named {name!r} exists; choose another name")
    if session.scalar(select(Area.id).where(Area.name == name)) is not None:
        raise taken
    west, south, east, north = geometry.bounds
    area = Area(
        name=name,
        description=description,
        geometry=dict(mapping(geometry)),
        west=west,
        south=south,
        east=east,
        north=north,
    )
    session.add(area)
    try:
        session.flush()
    except IntegrityError:  # a concurrent request took the name
        raise taken from None
    return area


def find_areas(
    session: Session,
    name_part: str | None,
    bbox: tuple[float, float, float, float] | None,
    limit: int,
) -> Sequence[Area]:
    """Areas by name, whose name contains `name_part` and whose outline overlaps `bbox`."""
    query = select(Area).order_by(Area.name).limit(limit)
    if name_part:
        query = query.where(func.lower(Area.name).contains(name_part.lower(), autoescape=True))
    if bbox is not None:
        west, south, east, north = bbox
        query = query.where(
            Area.west <= east, Area.east >= west, Area.south <= north, Area.north >= south
        )
    return session.scalars(query).all()


def delete_area(session: Session, area_id: int) -> None:
    """Delete an area nothing refers to; `Conflict` while it has imagery runs or missions."""
    area = found(session, Area, area_id, "area")
    used = session.scalar(select(func.count()).where(ImageryRun.area_id == area_id)) or 0
    used += session.scalar(select(func.count()).where(Mission.area_id == area_id)) or 0
    if used:
        raise Conflict(f"area {area_id} has imagery runs or missions; it is kept for their sake")
    session.delete(area)


def imagery_runs(session: Session, area_id: int) -> Sequence[ImageryRun]:
    """An area's imagery runs, newest first."""
    found(session, Area, area_id, "area")
    return session.scalars(
        select(ImageryRun).where(ImageryRun.area_id == area_id).order_by(ImageryRun.id.desc())
    ).all()


def newest_run(session: Session, area_id: int) -> ImageryRun | None:
    """An area's newest imagery run, if it has any."""
    return session.scalars(
        select(ImageryRun)
        .where(ImageryRun.area_id == area_id)
        .order_by(ImageryRun.id.desc())
        .limit(1)
    ).first()


def missions(session: Session, area_id: int | None, limit: int) -> Sequence[Mission]:
    """Missions, newest first, of one area or of all."""
    query = select(Mission).order_by(Mission.id.desc()).limit(limit)
    if area_id is not None:
        query = query.where(Mission.area_id == area_id)
    return session.scalars(query).all()


def mission_plans(session: Session, mission_id: int) -> list[tuple[LakeGraphRecord, Policy | None]]:
    """Every graph built for a mission, newest first, with the policy solved on it."""
    found(session, Mission, mission_id, "mission")
    rows = session.execute(
        select(LakeGraphRecord, Policy)
        .outerjoin(Policy, Policy.instance_id == LakeGraphRecord.instance_id)
        .where(LakeGraphRecord.mission_id == mission_id)
        .order_by(LakeGraphRecord.id.desc())
    )
    return [(graph, policy) for graph, policy in rows.tuples()]
