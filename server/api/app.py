"""The FastAPI application: `create_app(settings)` migrates the database and starts workers."""

import tempfile
import threading
import time
from collections.abc import AsyncIterator, Callable, Iterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Annotated

from fastapi import Depends, FastAPI, HTTPException, Query, Request, status
from fastapi import Path as PathParam
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, PlainTextResponse, Response
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker
from starlette.types import ASGIApp, Receive, Scope, Send

from server.api.schemas import (
    GraphOut,
    InstanceOut,
    JobOut,
    LakeJobIn,
    PlanJobIn,
    PolicyOut,
    StudyIn,
    StudyOut,
)
from server.api.security import find_token, role_allows
from server.db.engine import make_engine, migrate, session_scope
from server.db.models import Instance, Job, LakeGraphRecord, Policy, Study, Token
from server.imagery.grid import Grid
from server.jobs.queue import JobQueue
from server.jobs.runner import DaskLauncher, LocalRunner, ProcessLauncher
from server.settings import Settings
from server.studies import regret_csv, regret_plot
from shared.errors import VoyageurError
from shared.planning.instance import Instance as PcctpInstance

__all__ = ["create_app"]

bearer = HTTPBearer(auto_error=False)
MAX_ID = 2**63 - 1
RowId = Annotated[int, PathParam(ge=1, le=MAX_ID, description="a row id")]


class BodyLimit:
    """Refuse bodies over the limit (413) before reading them: a plain ASGI middleware."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            for name, value in scope["headers"]:
                if name == b"content-length" and value.isdigit() and int(value) > self.max_bytes:
                    response = JSONResponse(
                        status_code=413,
                        content={
                            "detail": f"request body of {value.decode()} bytes is over "
                            f"the limit of {self.max_bytes} bytes"
                        },
                    )
                    await response(scope, receive, send)
                    return
        await self.app(scope, receive, send)


class TokenCache:
    """Verified tokens for a few seconds, so hot reads need no database round trip.

    A revoked token stops working within `ttl_s`.
    """

    def __init__(self, ttl_s: float = 5.0) -> None:
        self.ttl_s = ttl_s
        self._entries: dict[str, tuple[float, str]] = {}
        self._lock = threading.Lock()

    def get(self, token: str) -> str | None:
        with self._lock:
            found = self._entries.get(token)
        if found is None or found[0] < time.monotonic():
            return None
        return found[1]

    def put(self, token: str, role: str) -> None:
        with self._lock:
            if len(self._entries) > 10_000:
                self._entries.clear()
            self._entries[token] = (time.monotonic() + self.ttl_s, role)


def create_app(settings: Settings | None = None, *, run_jobs: bool = True) -> FastAPI:
    settings = settings or Settings()
    url = settings.resolved_database_url

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        migrate(url)
        engine = make_engine(url)
        app.state.sessions = sessionmaker(engine, expire_on_commit=False)
        app.state.queue = JobQueue(app.state.sessions, settings.job_lease_s)
        runner = None
        if run_jobs and settings.workers > 0:
            launcher = (
                DaskLauncher(settings.dask_scheduler)
                if settings.dask_scheduler
                else ProcessLauncher()
            )
            runner = LocalRunner(
                url, app.state.queue, settings.workers, settings.job_poll_s, launcher
            )
            runner.start()
        yield
        if runner is not None:
            runner.stop()
        engine.dispose()

    app = FastAPI(title="Voyageur mission planning", version="0.1.0", lifespan=lifespan)
    app.state.settings = settings

    app.add_middleware(BodyLimit, max_bytes=settings.max_request_bytes)

    def get_session(request: Request) -> Iterator[Session]:
        """One session per request: committed on success, rolled back on error."""
        with session_scope(request.app.state.sessions) as session:
            yield session

    SessionDep = Annotated[Session, Depends(get_session)]
    tokens = TokenCache()

    def _role_of(token: str) -> str | None:
        with session_scope(app.state.sessions) as session:
            found = find_token(session, token)
            return None if found is None else found.role

    async def authorize(credentials: HTTPAuthorizationCredentials | None, needed: str) -> None:
        """The `principal` check for async routes: cached, no thread hop when warm."""
        if credentials is None:
            if needed == "viewer" and settings.public_read:
                return
            raise HTTPException(
                status.HTTP_401_UNAUTHORIZED,
                "a bearer token is required (voyageur token create)",
                headers={"WWW-Authenticate": "Bearer"},
            )
        role = tokens.get(credentials.credentials)
        if role is None:
            role = await run_in_threadpool(_role_of, credentials.credentials)
            if role is None:
                raise HTTPException(
                    status.HTTP_401_UNAUTHORIZED,
                    "unknown or revoked token",
                    headers={"WWW-Authenticate": "Bearer"},
                )
            tokens.put(credentials.credentials, role)
        if not role_allows(role, needed):
            raise HTTPException(
                status.HTTP_403_FORBIDDEN, f"this needs the {needed} role; the token is {role}"
            )

    def principal(needed: str) -> Callable[..., Token | None]:
        def check(
            session: SessionDep,
            credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)],
        ) -> Token | None:
            if credentials is None:
                if needed == "viewer" and settings.public_read:
                    return None
                raise HTTPException(
                    status.HTTP_401_UNAUTHORIZED,
                    "a bearer token is required (voyageur token create)",
                    headers={"WWW-Authenticate": "Bearer"},
                )
            token = find_token(session, credentials.credentials)
            if token is None:
                raise HTTPException(
                    status.HTTP_401_UNAUTHORIZED,
                    "unknown or revoked token",
                    headers={"WWW-Authenticate": "Bearer"},
                )
            if not role_allows(token.role, needed):
                raise HTTPException(
                    status.HTTP_403_FORBIDDEN,
                    f"this needs the {needed} role; the token is {token.role}",
                )
            return token

        return check

    Viewer = Annotated[Token | None, Depends(principal("viewer"))]
    Planner = Annotated[Token | None, Depends(principal("planner"))]

    def queue(request: Request) -> JobQueue:
        q: JobQueue = request.app.state.queue
        return q

    QueueDep = Annotated[JobQueue, Depends(queue)]

    def unprocessable(field: str, message: str) -> HTTPException:
        return HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            [{"loc": ["body", *field.split(".")], "msg": message, "type": "value_error"}],
        )

    @app.get("/healthz")
    def health(session: SessionDep) -> dict[str, str]:
        return {"status": "ok", "database": session.get_bind().dialect.name}

    @app.post("/v1/instances", status_code=201, response_model=InstanceOut)
    def create_instance(body: PcctpInstance, session: SessionDep, _: Planner) -> InstanceOut:
        targets, edges = len(body.targets), len(body.stochastic_edges)
        if targets > settings.max_targets:
            raise unprocessable(
                "targets", f"{targets} targets; the limit is {settings.max_targets}"
            )
        if edges > settings.max_stochastic_edges:
            raise unprocessable(
                "edges", f"{edges} stochastic edges; the limit is {settings.max_stochastic_edges}"
            )
        row = Instance(
            name=str(getattr(body, "name", "") or ""),
            document=body.model_dump(mode="json", exclude_none=True),
            targets=targets,
            stochastic_edges=edges,
        )
        session.add(row)
        session.flush()
        return InstanceOut(
            id=row.id,
            name=row.name,
            targets=targets,
            stochastic_edges=edges,
            created_at=row.created_at,
        )

    @app.get("/v1/instances/{instance_id}", response_model=InstanceOut)
    def get_instance(instance_id: RowId, session: SessionDep, _: Viewer) -> InstanceOut:
        row = session.get(Instance, instance_id)
        if row is None:
            raise HTTPException(404, f"instance {instance_id} does not exist")
        return InstanceOut(
            id=row.id,
            name=row.name,
            targets=row.targets,
            stochastic_edges=row.stochastic_edges,
            created_at=row.created_at,
            document=row.document,
        )

    def job_out(job: Job) -> JobOut:
        return JobOut.model_validate(job, from_attributes=True)

    @app.post("/v1/plan-jobs", status_code=202, response_model=JobOut)
    def create_plan_job(body: PlanJobIn, session: SessionDep, q: QueueDep, _: Planner) -> JobOut:
        if session.get(Instance, body.instance_id) is None:
            raise unprocessable("instance_id", f"instance {body.instance_id} does not exist")
        if body.time_limit_s is not None and body.time_limit_s > settings.max_job_seconds:
            raise unprocessable("time_limit_s", f"over the limit of {settings.max_job_seconds} s")
        params = {
            "instance_id": body.instance_id,
            "parameters": body.parameters.model_dump(exclude_none=True),
        }
        job_id = q.enqueue("plan", params, time_limit_s=body.time_limit_s, session=session)
        job = session.get(Job, job_id)
        assert job is not None
        return job_out(job)

    @app.get("/v1/jobs", response_model=list[JobOut])
    def list_jobs(
        session: SessionDep, _: Viewer, limit: Annotated[int, Query(ge=1, le=500)] = 50
    ) -> list[JobOut]:
        jobs = session.scalars(select(Job).order_by(Job.id.desc()).limit(limit))
        return [job_out(j) for j in jobs]

    @app.get("/v1/jobs/{job_id}", response_model=JobOut)
    def get_job(job_id: RowId, session: SessionDep, _: Viewer) -> JobOut:
        job = session.get(Job, job_id)
        if job is None:
            raise HTTPException(404, f"job {job_id} does not exist")
        return job_out(job)

    @app.post("/v1/jobs/{job_id}/cancel", response_model=JobOut)
    def cancel_job(job_id: RowId, session: SessionDep, q: QueueDep, _: Planner) -> JobOut:
        if q.cancel(job_id) is None:
            raise HTTPException(404, f"job {job_id} does not exist")
        session.expire_all()
        job = session.get(Job, job_id)
        assert job is not None
        return job_out(job)

    policy_cache: dict[int, bytes] = {}

    def load_policy(policy_id: int) -> bytes | None:
        with session_scope(app.state.sessions) as session:
            policy = session.get(Policy, policy_id)
            if policy is None:
                return None
            out = PolicyOut.model_validate(policy, from_attributes=True)
            return out.model_dump_json().encode()

    @app.get("/v1/policies/{policy_id}", response_model=PolicyOut)
    async def get_policy(
        policy_id: RowId,
        credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)],
    ) -> Response:
        """A stored policy. Policies never change once written, so their JSON is cached."""
        await authorize(credentials, "viewer")
        body = policy_cache.get(policy_id)
        if body is None:
            body = await run_in_threadpool(load_policy, policy_id)
            if body is None:
                raise HTTPException(404, f"policy {policy_id} does not exist")
            if len(policy_cache) >= 512:
                policy_cache.pop(next(iter(policy_cache)))
            policy_cache[policy_id] = body
        return Response(body, media_type="application/json")

    @app.post("/v1/studies", status_code=202, response_model=JobOut)
    def create_study(body: StudyIn, session: SessionDep, q: QueueDep, _: Planner) -> JobOut:
        size = (
            body.suite.per_cell
            * (body.suite.max_edges - body.suite.min_edges + 1)
            * (body.suite.max_targets - body.suite.min_targets + 1)
        )
        if size > settings.max_study_instances:
            raise unprocessable(
                "suite", f"{size} instances; the limit is {settings.max_study_instances}"
            )
        if size <= 0:
            raise unprocessable("suite", "the suite is empty: check the min/max ranges")
        params = body.model_dump(exclude_none=True)
        job_id = q.enqueue("study", params, session=session)
        job = session.get(Job, job_id)
        assert job is not None
        return job_out(job)

    def study_row(session: Session, study_id: int) -> Study:
        study = session.get(Study, study_id)
        if study is None:
            raise HTTPException(404, f"study {study_id} does not exist")
        return study

    @app.get("/v1/studies/{study_id}", response_model=StudyOut)
    def get_study(study_id: RowId, session: SessionDep, _: Viewer) -> StudyOut:
        study = study_row(session, study_id)
        return StudyOut(id=study.id, job_id=study.job_id, spec=study.spec, summary=study.summary)

    @app.get("/v1/studies/{study_id}/regret.csv", response_class=PlainTextResponse)
    def get_study_csv(study_id: RowId, session: SessionDep, _: Viewer) -> PlainTextResponse:
        study = study_row(session, study_id)
        return PlainTextResponse(regret_csv(study.rows), media_type="text/csv")

    @app.get("/v1/studies/{study_id}/regret.png", response_class=Response)
    def get_study_png(study_id: RowId, session: SessionDep, _: Viewer) -> Response:
        study = study_row(session, study_id)
        with tempfile.TemporaryDirectory() as tmp:
            picture = regret_plot(study.rows, Path(tmp) / "regret.png").read_bytes()
        return Response(picture, media_type="image/png")

    @app.post("/v1/lake-jobs", status_code=202, response_model=JobOut)
    def create_lake_job(body: LakeJobIn, session: SessionDep, q: QueueDep, _: Planner) -> JobOut:
        if (body.bbox is None) == (body.area is None):
            raise unprocessable("bbox", "give the area as bbox or as area (a GeoJSON polygon)")
        try:
            Grid.for_area(list(body.bbox) if body.bbox else body.area)
        except VoyageurError as exc:
            raise unprocessable("area" if body.area else "bbox", str(exc)) from None
        if body.catalog is not None:
            where = Path(body.catalog).expanduser().resolve()
            roots = settings.allowed_catalog_roots
            if not any(where.is_relative_to(r.resolve()) for r in roots):
                raise unprocessable(
                    "catalog", "catalogues must lie under " + ", ".join(str(r) for r in roots)
                )
        params = body.model_dump(mode="json", exclude={"bbox"})
        params["area"] = list(body.bbox) if body.bbox else body.area
        job_id = q.enqueue("lake", params, session=session)
        params["folder"] = str(settings.resolved_data_dir / "areas" / f"job-{job_id}")
        job = session.get(Job, job_id)
        assert job is not None
        job.params = params
        session.flush()
        return job_out(job)

    def graph_row(session: Session, graph_id: int) -> LakeGraphRecord:
        record = session.get(LakeGraphRecord, graph_id)
        if record is None:
            raise HTTPException(404, f"graph {graph_id} does not exist")
        return record

    @app.get("/v1/graphs/{graph_id}", response_model=GraphOut)
    def get_graph(graph_id: RowId, session: SessionDep, _: Viewer) -> GraphOut:
        return GraphOut.model_validate(graph_row(session, graph_id), from_attributes=True)

    @app.get("/v1/graphs/{graph_id}/water.png", response_class=Response)
    def get_graph_water(graph_id: RowId, session: SessionDep, _: Viewer) -> Response:
        """The water-probability overlay; its WGS84 bounds are the graph's `bounds`."""
        path = Path(graph_row(session, graph_id).folder) / "water_overlay.png"
        if not path.exists():
            raise HTTPException(404, f"graph {graph_id} has no water overlay on this server")
        return Response(path.read_bytes(), media_type="image/png")

    return app
