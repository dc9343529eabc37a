"""Kill -9 the server in the middle of a job: after a restart the job runs to the end, once."""

from __future__ import annotations

import os
import signal
import time

import httpx
from sqlalchemy import func, select
from sqlalchemy.orm import sessionmaker

from server.api.security import create_token
from server.db.engine import make_engine, migrate, session_scope
from server.db.models import Policy
from shared.net import free_port
from tests.fixtures.instances import hard_instance
from tests.fixtures.servers import start_server


def test_job_survives_kill_minus_nine(tmp_path):
    url = f"sqlite:///{tmp_path / 'voyageur.db'}"
    migrate(url)
    engine = make_engine(url)
    with session_scope(sessionmaker(engine)) as s:
        token = create_token(s, "test", "planner")
    headers = {"Authorization": f"Bearer {token}"}
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    server = start_server(tmp_path, port)
    try:
        # A hard instance, searched for a fixed 4 s: long enough to be killed in the middle.
        hard = hard_instance()
        instance = httpx.post(f"{base}/v1/instances", json=hard, headers=headers).json()
        job = httpx.post(
            f"{base}/v1/plan-jobs",
            headers=headers,
            json={"instance_id": instance["id"], "parameters": {"time_limit_s": 4}},
        ).json()
        for _ in range(100):
            state = httpx.get(f"{base}/v1/jobs/{job['id']}", headers=headers).json()
            if state["status"] == "running":
                break
            time.sleep(0.1)
        assert state["status"] == "running"
        time.sleep(1.0)
        os.killpg(server.pid, signal.SIGKILL)  # the server and its job process, at once
        server.wait()
        server = start_server(tmp_path, port)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            state = httpx.get(f"{base}/v1/jobs/{job['id']}", headers=headers).json()
            if state["status"] in {"succeeded", "failed"}:
                break
            time.sleep(0.3)
        assert state["status"] == "succeeded", state
        assert state["attempts"] == 2
        with sessionmaker(engine)() as s:
            stored = s.scalar(
                select(func.count()).select_from(Policy).where(Policy.job_id == job["id"])
            )
        assert stored == 1
    finally:
        os.killpg(server.pid, signal.SIGKILL)
        server.wait()
        engine.dispose()
