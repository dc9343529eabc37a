"""Typed SQLAlchemy 2 models. Relationships load lazily only when asked (`lazy="raise"`)."""

from __future__ import annotations

import datetime as dt
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    BigInteger,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    UniqueConstraint,
    func,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column
from sqlalchemy.types import TypeDecorator

__all__ = [
    "Area",
    "Base",
    "Boat",
    "Execution",
    "ExecutionCommand",
    "ExecutionStateRecord",
    "ImageryRun",
    "Instance",
    "Job",
    "JobLog",
    "LakeGraphRecord",
    "LakeStudy",
    "LakeStudyLake",
    "Mission",
    "Policy",
    "Study",
    "Token",
    "UtcDateTime",
    "utcnow",
]


def utcnow() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


class UtcDateTime(TypeDecorator[dt.datetime]):
    """Timestamps in UTC, read back time-zone aware on every database.

    PostgreSQL keeps the zone (timestamptz); SQLite keeps none, so values are stored as UTC
    and read back as UTC, and both databases answer `...+00:00`.
    """

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect: Dialect) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError(f"timestamp {value.isoformat()} has no time zone; give it in UTC")
        return value.astimezone(dt.UTC)

    def process_result_value(
        self, value: dt.datetime | None, dialect: Dialect
    ) -> dt.datetime | None:
        if value is not None and value.tzinfo is None:
            return value.replace(tzinfo=dt.UTC)
        return value


class Base(DeclarativeBase):
    type_annotation_map: ClassVar[dict[Any, Any]] = {
        dict[str, Any]: JSON,
        dt.datetime: UtcDateTime(),
    }


class Token(Base):
    """An API token, stored as its SHA-256 (tokens are long random strings)."""

    __tablename__ = "tokens"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    role: Mapped[str] = mapped_column(String(20))
    token_hash: Mapped[str] = mapped_column(String(64), unique=True, index=True)
    boat: Mapped[str | None] = mapped_column(String(200), default=None)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow, server_default=func.now())
    revoked_at: Mapped[dt.datetime | None] = mapped_column(default=None)
    expires_at: Mapped[dt.datetime | None] = mapped_column(default=None)


class Instance(Base):
    """A PCCTP instance (FORMAT.md), as uploaded or built from imagery."""

    __tablename__ = "instances"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), default="")
    document: Mapped[dict[str, Any]]
    targets: Mapped[int] = mapped_column(Integer)
    stochastic_edges: Mapped[int] = mapped_column(Integer)

    @classmethod
    def of_document(cls, document: dict[str, Any], name: str) -> Instance:
        """A row for a built instance document, its counts taken from it."""
        return cls(
            name=name,
            document=document,
            targets=len(document["targets"]),
            stochastic_edges=sum(1 for e in document["edges"] if e.get("p_block", 0) > 0),
        )

    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow, server_default=func.now())


class Job(Base):
    """A unit of long work with its status, progress, lease and result.

    A worker owns a running job while its lease lasts; a job whose lease ran out (its worker
    died) goes back to the queue. Results are written together with the status, guarded by the
    owner and attempt, so a job completes exactly once.
    """

    __tablename__ = "jobs"

    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[str] = mapped_column(String(40), index=True)
    status: Mapped[str] = mapped_column(String(20), index=True, default="queued")
    params: Mapped[dict[str, Any]]
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    message: Mapped[str] = mapped_column(Text, default="")
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    worker: Mapped[str | None] = mapped_column(String(100), default=None)
    lease_until: Mapped[dt.datetime | None] = mapped_column(default=None)
    time_limit_s: Mapped[float | None] = mapped_column(Float, default=None)
    cancel_requested: Mapped[bool] = mapped_column(default=False)
    result: Mapped[dict[str, Any] | None] = mapped_column(JSON, default=None)
    error: Mapped[str | None] = mapped_column(Text, default=None)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow, server_default=func.now())
    started_at: Mapped[dt.datetime | None] = mapped_column(default=None)
    finished_at: Mapped[dt.datetime | None] = mapped_column(default=None)


class JobLog(Base):
    __tablename__ = "job_logs"

    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    message: Mapped[str] = mapped_column(Text)


class Policy(Base):
    """A solved policy (exchange format) with its statistics."""

    __tablename__ = "policies"

    id: Mapped[int] = mapped_column(primary_key=True)
    instance_id: Mapped[int] = mapped_column(ForeignKey("instances.id"), index=True)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id"), unique=True, default=None)
    status: Mapped[str] = mapped_column(String(20))
    expected_cost: Mapped[float] = mapped_column(Float)
    lower_bound: Mapped[float] = mapped_column(Float)
    document: Mapped[dict[str, Any]]
    statistics: Mapped[dict[str, Any]]
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow, server_default=func.now())


class Study(Base):
    """A batch study: every method on many instances; one row per instance."""

    __tablename__ = "studies"

    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id"), unique=True, default=None)
    spec: Mapped[dict[str, Any]]
    rows: Mapped[list[dict[str, Any]]] = mapped_column(JSON)
    summary: Mapped[dict[str, Any]]
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow, server_default=func.now())


class LakeStudy(Base):
    """A study over real lake outlines (`server.lake_studies`); its lakes are rows of their
    own, written as each finishes, so an interrupted study resumes where it stopped."""

    __tablename__ = "lake_studies"

    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id"), unique=True, default=None)
    spec: Mapped[dict[str, Any]]
    lakes_total: Mapped[int] = mapped_column(Integer)
    folder: Mapped[str] = mapped_column(Text)
    summary: Mapped[dict[str, Any] | None] = mapped_column(JSON, default=None)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow, server_default=func.now())


class LakeStudyLake(Base):
    """One lake of a lake study: its outline, outcome (done or failed, and why) and the rows
    of its target sets (each with its instance, graph and policy ids)."""

    __tablename__ = "lake_study_lakes"
    __table_args__ = (UniqueConstraint("study_id", "lake_index"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(
        ForeignKey("lake_studies.id", ondelete="CASCADE"), index=True
    )
    lake_index: Mapped[int] = mapped_column(Integer)
    name: Mapped[str] = mapped_column(String(200))
    status: Mapped[str] = mapped_column(String(20))
    reason: Mapped[str | None] = mapped_column(Text, default=None)
    outline: Mapped[dict[str, Any]]
    sets: Mapped[list[dict[str, Any]]] = mapped_column(JSON)
    details: Mapped[dict[str, Any]]
    seconds: Mapped[float] = mapped_column(Float)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow, server_default=func.now())


class Area(Base):
    """A named lake or part of one: a WGS84 polygon and its bounding box (indexed, for search)."""

    __tablename__ = "areas"
    __table_args__ = (Index("ix_areas_bbox", "west", "south", "east", "north"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    description: Mapped[str] = mapped_column(Text, default="")
    geometry: Mapped[dict[str, Any]]  # GeoJSON Polygon, WGS84
    west: Mapped[float] = mapped_column(Float)
    south: Mapped[float] = mapped_column(Float)
    east: Mapped[float] = mapped_column(Float)
    north: Mapped[float] = mapped_column(Float)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow, server_default=func.now())


class ImageryRun(Base):
    """Scenes fetched for an area and what came of them: water probability, overlays."""

    __tablename__ = "imagery_runs"

    id: Mapped[int] = mapped_column(primary_key=True)
    area_id: Mapped[int] = mapped_column(ForeignKey("areas.id"), index=True)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id"), unique=True, default=None)
    query: Mapped[dict[str, Any]]
    folder: Mapped[str] = mapped_column(Text)
    overlays: Mapped[dict[str, Any]]  # layer -> {file, bounds, title}
    summary: Mapped[dict[str, Any]]
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow, server_default=func.now())


class Mission(Base):
    """What a scientist asks for in an area: a start, targets and the options to plan with."""

    __tablename__ = "missions"

    id: Mapped[int] = mapped_column(primary_key=True)
    area_id: Mapped[int] = mapped_column(ForeignKey("areas.id"), index=True)
    name: Mapped[str] = mapped_column(String(200), default="")
    start: Mapped[list[float]] = mapped_column(JSON)  # lon, lat
    targets: Mapped[list[list[float]]] = mapped_column(JSON)
    graph_options: Mapped[dict[str, Any]]
    solver_options: Mapped[dict[str, Any]]
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow, server_default=func.now())
    updated_at: Mapped[dt.datetime] = mapped_column(default=utcnow, onupdate=utcnow)


class LakeGraphRecord(Base):
    """A lake graph built from imagery: its instance, GeoJSON, and the water raster's files."""

    __tablename__ = "lake_graphs"

    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id"), unique=True, default=None)
    instance_id: Mapped[int] = mapped_column(ForeignKey("instances.id"))
    imagery_run_id: Mapped[int | None] = mapped_column(
        ForeignKey("imagery_runs.id"), index=True, default=None
    )
    mission_id: Mapped[int | None] = mapped_column(
        ForeignKey("missions.id"), index=True, default=None
    )
    geojson: Mapped[dict[str, Any]]
    bounds: Mapped[list[float]] = mapped_column(JSON)  # WGS84 west, south, east, north
    folder: Mapped[str] = mapped_column(Text)
    summary: Mapped[dict[str, Any]]
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow, server_default=func.now())


class Boat(Base):
    __tablename__ = "boats"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow, server_default=func.now())


class Execution(Base):
    """A boat running a stored policy."""

    __tablename__ = "executions"

    id: Mapped[int] = mapped_column(primary_key=True)
    boat_id: Mapped[int] = mapped_column(ForeignKey("boats.id"), index=True)
    policy_id: Mapped[int] = mapped_column(ForeignKey("policies.id"))
    status: Mapped[str] = mapped_column(String(20), default="active")
    started_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    ended_at: Mapped[dt.datetime | None] = mapped_column(default=None)


class ExecutionStateRecord(Base):
    """One execution state as the boat sent it; (execution, seq) is unique."""

    __tablename__ = "execution_states"
    __table_args__ = (UniqueConstraint("execution_id", "seq"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    execution_id: Mapped[int] = mapped_column(ForeignKey("executions.id"), index=True)
    seq: Mapped[int] = mapped_column(BigInteger)
    received_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    state: Mapped[dict[str, Any]]


class ExecutionCommand(Base):
    """An operator's command to the boat running an execution, kept for the boat to fetch."""

    __tablename__ = "execution_commands"

    id: Mapped[int] = mapped_column(primary_key=True)
    execution_id: Mapped[int] = mapped_column(ForeignKey("executions.id"), index=True)
    command: Mapped[str] = mapped_column(String(40))
    edge: Mapped[str | None] = mapped_column(String(100), default=None)
    node: Mapped[str | None] = mapped_column(String(100), default=None)  # add_target's
    issued_by: Mapped[str] = mapped_column(String(200), default="")
    issued_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class PassageObservation(Base):
    """One attempt of an uncertain passage by a boat: what it found, where and when.

    `edge` is the passage as its execution's instance names it ('u-v'); `lon`, `lat` the
    middle of its waterway, by which a later lake graph of the same lake (other node ids)
    finds it again. One row per execution and passage: a passage's state never changes
    within a mission."""

    __tablename__ = "passage_observations"
    __table_args__ = (
        UniqueConstraint("execution_id", "edge"),
        Index("ix_passage_observations_lonlat", "lon", "lat"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    execution_id: Mapped[int] = mapped_column(ForeignKey("executions.id"), index=True)
    instance_id: Mapped[int] = mapped_column(ForeignKey("instances.id"), index=True)
    edge: Mapped[str] = mapped_column(String(100))
    outcome: Mapped[str] = mapped_column(String(20))  # traversable | blocked
    lon: Mapped[float | None] = mapped_column(Float, default=None)
    lat: Mapped[float | None] = mapped_column(Float, default=None)
    observed_at: Mapped[dt.datetime] = mapped_column()
    season: Mapped[str] = mapped_column(String(10))


class ExecutionReplan(Base):
    """A policy a boat solved on board mid-mission, as its state carried it: why, from
    which node, and the tree, for the live page to draw."""

    __tablename__ = "execution_replans"
    __table_args__ = (UniqueConstraint("execution_id", "number"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    execution_id: Mapped[int] = mapped_column(ForeignKey("executions.id"), index=True)
    number: Mapped[int] = mapped_column()
    policy_sha256: Mapped[str] = mapped_column(String(64))
    reason: Mapped[str] = mapped_column(String(300))
    node: Mapped[str] = mapped_column(String(100))
    status: Mapped[str] = mapped_column(String(40))
    expected_cost_m: Mapped[float | None] = mapped_column(Float, default=None)
    dropped_targets: Mapped[list[str]] = mapped_column(JSON)
    document: Mapped[dict[str, Any]]
    received_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
