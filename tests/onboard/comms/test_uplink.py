"""States posted over REST when Zenoh is not configured: a server that dies and comes back
gets every state, and the boat never waited."""

from __future__ import annotations

import datetime as dt
import time

import httpx
import pytest
from sqlalchemy.orm import sessionmaker

from onboard.comms.uplink import RestUplink
from server.api.security import create_token
from server.db.engine import make_engine, migrate, session_scope
from shared.messages import ExecutionState
from tests.fixtures.instances import reference_cases
from tests.fixtures.servers import Server
from tests.fixtures.waiting import wait_until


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
        wait_until(lambda: uplink.sent == 50, 20, "the first 50 states posted")
        server.kill()
        for seq in range(50, 120):
            uplink.send(_state(seq))
        # The boat never waits for the link: each send only queues, the uplink's own thread
        # posts, and while the server is down everything stays queued.
        assert uplink.pending == 70
        wait_until(lambda: uplink.failures >= 1, 20, "a post to the stopped server failing")
        assert uplink.pending == 70
        server.start()
        wait_until(lambda: uplink.pending == 0, 30, "the queued states posted")
    finally:
        uplink.close()
    got = httpx.get(
        f"{server.url}/v1/executions/{execution}/states",
        headers={"Authorization": f"Bearer {server.tokens['operator']}"},
    ).json()
    assert [s["seq"] for s in got] == list(range(120))


def test_a_rest_boat_fetches_its_commands_and_verifies_them(server):
    """A boat that reaches the server only over REST answered "sent" to an emergency stop
    and sailed on: nothing on board fetched commands (issue 42, finding 10)."""
    from shared.signing import CommandVerifier

    execution = _execution(server)
    operator = {"Authorization": f"Bearer {server.tokens['operator']}"}
    key = httpx.get(f"{server.url}/v1/command-key").json()["public_key"]
    verifier = CommandVerifier(key)
    got = []

    def on_command(command):
        if verifier.verify(command):
            got.append(command)

    uplink = RestUplink(
        server.url, server.tokens["boat"], execution, on_command=on_command, command_poll_s=0.2
    )
    try:
        for name in ("pause", "estop"):
            sent = httpx.post(
                f"{server.url}/v1/executions/{execution}/commands",
                json={"command": name},
                headers=operator,
            )
            assert sent.status_code == 201, sent.text
        wait_until(lambda: len(got) == 2, 20, "both commands fetched")
        assert [c.command for c in got] == ["pause", "estop"]
        polled = uplink.command_polls
        wait_until(lambda: uplink.command_polls >= polled + 3, 20, "three more polls")
        assert uplink.commands_fetched == 2 and uplink.last_command_id == got[-1].id
    finally:
        uplink.close()


def test_the_boats_link_takes_a_rest_command_as_it_takes_one_over_zenoh(server, tmp_path):
    """Signed by the server and fresh: kept for the control loop; its id then acknowledged
    in the boat's state (`last_command_id`), which is what the live page reads."""
    from onboard.comms.link import BoatLink, LinkOptions
    from shared.net import free_port

    execution = _execution(server)
    key = httpx.get(f"{server.url}/v1/command-key").json()["public_key"]
    options = LinkOptions(
        state_dir=tmp_path / "boat",
        listen=(f"tcp/127.0.0.1:{free_port()}",),
        command_key=key,
        server_url=server.url,
        token=server.tokens["boat"],
    )
    link = BoatLink("ASV-1", execution, options, resumed=False)
    try:
        assert link.uplink is not None
        sent = httpx.post(
            f"{server.url}/v1/executions/{execution}/commands",
            json={"command": "estop"},
            headers={"Authorization": f"Bearer {server.tokens['operator']}"},
        ).json()
        taken: list = []

        def took() -> bool:
            taken.extend(link.pending_commands(0.0))
            return bool(taken)

        wait_until(took, 20, "the estop")
        assert [(c.id, c.command) for c in taken] == [(sent["id"], "estop")]
        assert link.rejected == 0
    finally:
        link.close()
