"""The FastAPI application: `create_app(settings)` migrates the database and starts workers."""

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from anyio import to_thread
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import sessionmaker
from starlette.exceptions import HTTPException as StarletteHTTPException

from server.api import jobs, web
from server.api.admission import Admission, AdmissionControl, DatabaseGate
from server.api.checks import (
    BodyLimit,
    conflict,
    method_not_allowed,
    refused,
    validation_failed,
)
from server.api.deps import SessionDep, TokenCache
from server.api.limits import state_limits_in_openapi
from server.api.redact import install_redaction
from server.areas import routes as areas
from server.db.engine import make_engine, migrate
from server.errors import Conflict, Forbidden, NotFound
from server.jobs.queue import JobQueue
from server.jobs.runner import DaskLauncher, LocalRunner, ProcessLauncher
from server.live import routes as live
from server.live.hub import LiveHub
from server.planning import lake_studies, lakes, studies
from server.planning import routes as planning
from server.settings import Settings
from shared.signing import CommandSigner

__all__ = ["create_app"]


def create_app(settings: Settings | None = None, *, run_jobs: bool = True) -> FastAPI:
    settings = settings or Settings()
    url = settings.resolved_database_url
    install_redaction()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        migrate(url)
        engine = make_engine(url, settings.database_connections)
        # Sync routes run on AnyIO's worker threads: enough for every admitted request and
        # the streams' reads, so none of them waits on a thread while holding a connection.
        to_thread.current_default_thread_limiter().total_tokens = max(
            40, settings.database_connections
        )
        app.state.stream_gate = DatabaseGate(settings.stream_database_slots)
        app.state.sessions = sessionmaker(engine, expire_on_commit=False)
        app.state.queue = JobQueue(
            app.state.sessions, settings.job_lease_s, settings.max_job_seconds
        )
        app.state.live = LiveHub()
        app.state.signer = CommandSigner.load_or_create(
            settings.resolved_data_dir / "keys" / "command_signing.pem"
        )
        runner = None
        if run_jobs and settings.workers > 0:
            launcher = (
                DaskLauncher(settings.dask_scheduler)
                if settings.dask_scheduler
                else ProcessLauncher(spare=settings.warm_job_process)
            )
            runner = LocalRunner(
                url, app.state.queue, settings.workers, settings.job_poll_s, launcher
            )
            runner.start()
        bridge = None
        if settings.zenoh_listen or settings.zenoh_connect:
            from server.live.zenoh_bridge import ZenohBridge

            bridge = ZenohBridge(
                settings, app.state.sessions, app.state.live, asyncio.get_running_loop()
            )
        app.state.zenoh = bridge
        yield
        if bridge is not None:
            bridge.close()
        if runner is not None:
            runner.stop()
        engine.dispose()

    app = FastAPI(title="Voyageur mission planning", version="0.1.0", lifespan=lifespan)
    app.state.settings = settings
    app.state.tokens = TokenCache()
    app.state.policy_cache = {}
    app.state.admission = Admission(
        settings.max_concurrent_requests,
        settings.max_waiting_requests,
        settings.max_queue_wait_s,
    )
    app.add_middleware(AdmissionControl, admission=app.state.admission)
    app.add_middleware(BodyLimit, max_bytes=settings.max_request_bytes)
    app.add_exception_handler(RequestValidationError, validation_failed)
    app.add_exception_handler(IntegrityError, conflict)
    app.add_exception_handler(StarletteHTTPException, method_not_allowed)
    app.add_exception_handler(NotFound, refused)
    app.add_exception_handler(Forbidden, refused)
    app.add_exception_handler(Conflict, refused)

    @app.get("/healthz")
    def health(request: Request, session: SessionDep) -> dict[str, str | int]:
        """Liveness, the database's kind, and this process's open live streams."""
        return {
            "status": "ok",
            "database": session.get_bind().dialect.name,
            "live_streams": request.app.state.live.streams,
        }

    for module in (planning, jobs, areas, studies, lakes, lake_studies, live, web):
        app.include_router(module.router)
    web.mount_web(app, settings.web_dir)
    state_limits_in_openapi(app, settings)
    return app
