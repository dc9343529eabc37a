"""States posted over REST when Zenoh is not configured: a server that dies and comes back
gets every state, and the boat never waited."""

from __future__ import annotations

import datetime as dt
import time

import httpx
import pytest
from sqlalchemy.orm import sessionmaker

from onboard.uplink import RestUplink
from server.api.security import create_token
from server.db.engine import make_engine, migrate, session_scope
from shared.messages import ExecutionState
from tests.fixtures.instances import reference_cases
from tests.fixtures.servers import Server


@pytest.fixture
def server(tmp_path):
    s = Server(tmp_path, tmp_path)
    migrate(s.database_url)
    engine = make_engine(s.database_url)
    with session_scope(sessionmaker(engine)) as session:
        for role in ("planner", "operator", "admin"):
            s.tokens[role] = create_token(session, role, role)
        s.tokens["boat"] = create_token(session, "asv", "boat", boat="ASV-1")
    engine.dispose()
    s.start()
    yield s
    s.kill()


def _execution(server) -> int:
    def h(role):
        return {"Authorization": f"Bearer {server.tokens[role]}"}

    case = dict(reference_cases())["lake_3"]
    with httpx.Client(base_url=server.url, timeout=30) as c:
        instance = c.post("/v1/instances", json=case, headers=h("planner")).json()["id"]
        job = c.post("/v1/plan-jobs", json={"instance_id": instance}, headers=h("planner")).json()
        for _ in range(300):
            done = c.get(f"/v1/jobs/{job['id']}", headers=h("planner")).json()
            if done["status"] == "succeeded":
                break
            time.sleep(0.2)
        c.post("/v1/boats", json={"name": "ASV-1"}, headers=h("admin"))
        made = c.post(
            "/v1/executions",
            json={"boat": "ASV-1", "policy_id": done["result"]["policy_id"]},
            headers=h("operator"),
        )
        return int(made.json()["id"])


def _state(seq):
    return ExecutionState(seq=seq, time_utc=dt.datetime.now(dt.UTC), lon=7.0, lat=46.0)


def test_states_queue_while_the_server_is_down_and_all_arrive(server):
    execution = _execution(server)
    uplink = RestUplink(server.url, server.tokens["boat"], execution, retry_s=0.2)
    try:
        for seq in range(50):
            uplink.send(_state(seq))
        deadline = time.monotonic() + 20
        while uplink.sent < 50 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert uplink.sent == 50
        server.kill()
        began = time.perf_counter()
        for seq in range(50, 120):
            uplink.send(_state(seq))
        assert time.perf_counter() - began < 0.5  # the boat never waits for the link
        time.sleep(1.0)
        assert uplink.pending == 70 and uplink.failures >= 1
        server.start()
        deadline = time.monotonic() + 30
        while uplink.pending and time.monotonic() < deadline:
            time.sleep(0.1)
    finally:
        uplink.close()
    got = httpx.get(
        f"{server.url}/v1/executions/{execution}/states",
        headers={"Authorization": f"Bearer {server.tokens['operator']}"},
    ).json()
    assert [s["seq"] for s in got] == list(range(120))
