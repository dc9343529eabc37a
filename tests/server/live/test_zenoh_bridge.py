"""A boat publishing its state over a real Zenoh session on loopback reaches the server."""

from __future__ import annotations

import datetime as dt
import json

import pytest
import zenoh
from fastapi.testclient import TestClient
from sqlalchemy.orm import sessionmaker

from server.api.security import create_token
from server.app import create_app
from server.db.engine import make_engine, migrate, session_scope
from server.db.models import Boat, Execution, Instance, Policy
from server.settings import Settings
from shared.messages import execution_state_key
from shared.net import free_port
from shared.zenoh_link import zenoh_config
from tests.fixtures.waiting import matching, wait_until


@pytest.fixture
def server_and_boat(tmp_path):
    url = f"sqlite:///{tmp_path / 'voyageur.db'}"
    migrate(url)
    engine = make_engine(url)
    with session_scope(sessionmaker(engine)) as s:
        token = create_token(s, "viewer", "viewer")
        instance = Instance(name="x", document={}, targets=0, stochastic_edges=0)
        s.add(instance)
        s.flush()
        policy = Policy(
            instance_id=instance.id,
            status="exact",
            expected_cost=0,
            lower_bound=0,
            document={},
            statistics={},
        )
        boat = Boat(name="ASV-1")
        s.add_all([policy, boat])
        s.flush()
        execution = Execution(boat_id=boat.id, policy_id=policy.id, status="active")
        s.add(execution)
        s.flush()
        execution_id = execution.id
    engine.dispose()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    settings = Settings(database_url=url, workers=0, zenoh_listen=[endpoint])
    with TestClient(create_app(settings)) as client:
        boat_session = zenoh.open(zenoh_config([], [endpoint]))
        try:
            yield client, token, boat_session, execution_id
        finally:
            boat_session.close()


def publish(session, boat, execution_id, seq):
    state = {
        "seq": seq,
        "time_utc": dt.datetime.now(dt.UTC).isoformat(),
        "lon": 7.0,
        "lat": 46.0,
        "heading_rad": 1.0,
        "speed_mps": 1.5,
    }
    session.put(execution_state_key(boat, execution_id), json.dumps(state).encode())


def test_states_published_over_zenoh_are_stored_and_streamed(server_and_boat):
    client, token, boat, execution_id = server_and_boat
    headers = {"Authorization": f"Bearer {token}"}
    # The server's subscription has reached the boat's session: puts now find it.
    probe = boat.declare_publisher(execution_state_key("ASV-1", execution_id))
    wait_until(lambda: matching(probe), 10, "the server's subscriber")
    probe.undeclare()
    for seq in range(3):
        publish(boat, "ASV-1", execution_id, seq)
    publish(boat, "ASV-2", execution_id, 9)  # not this execution's boat: refused

    def seen() -> list[int]:
        states = client.get(f"/v1/executions/{execution_id}/states", headers=headers).json()
        return [s["seq"] for s in states]

    wait_until(lambda: len(seen()) >= 3, 10, "three states stored")
    assert seen() == [0, 1, 2]
    bridge = client.app.state.zenoh
    wait_until(lambda: bridge.rejected >= 1, 5, "the other boat's state refused")
    assert bridge.rejected == 1 and bridge.received == 3
    with client.websocket_connect(f"/v1/executions/{execution_id}/live?after_seq=2") as ws:
        ws.send_json({"token": token})
        publish(boat, "ASV-1", execution_id, 3)
        assert ws.receive_json()["seq"] == 3
