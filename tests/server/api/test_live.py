"""Boats post execution state; maps replay the history and follow it live over WebSocket."""

from __future__ import annotations

import datetime as dt

import pytest
from fastapi.testclient import TestClient
from sqlalchemy.orm import sessionmaker

from server.api.security import create_token
from server.app import create_app
from server.db.engine import make_engine, migrate, session_scope
from server.settings import Settings
from shared.planning.solve import solve
from tests.fixtures.instances import reference_cases


@pytest.fixture(scope="module")
def setup(database_url):
    migrate(database_url)
    engine = make_engine(database_url)
    with session_scope(sessionmaker(engine)) as s:
        tokens = {r: create_token(s, r, r) for r in ("viewer", "planner", "operator", "admin")}
        tokens["boat"] = create_token(s, "asv-1", "boat", boat="ASV-1")
        tokens["other_boat"] = create_token(s, "asv-2", "boat", boat="ASV-2")
    engine.dispose()
    settings = Settings(database_url=database_url, workers=0)
    with TestClient(create_app(settings)) as client:
        yield client, tokens


def h(tokens, role):
    return {"Authorization": f"Bearer {tokens[role]}"}


def state(seq, **extra):
    return {
        "seq": seq,
        "time_utc": dt.datetime(2026, 6, 1, 10, 0, seq % 60, tzinfo=dt.UTC).isoformat(),
        "lon": 7.05,
        "lat": 46.2 + seq * 1e-5,
        "heading_rad": 0.5,
        "speed_mps": 1.2,
        "edge_states": {"9-10": "ambiguous"},
        "timer_edge": "9-10",
        "timer_remaining_s": 100.0 - seq,
        **extra,
    }


@pytest.fixture(scope="module")
def execution(setup):
    client, tokens = setup
    case = dict(reference_cases())["lake_3"]
    instance = client.post("/v1/instances", json=case, headers=h(tokens, "planner")).json()
    # Store a policy through the same path a plan job uses.
    from server.db.models import Policy

    result = solve(case)
    with session_scope(client.app.state.sessions) as s:
        policy = Policy(
            instance_id=instance["id"],
            status="exact",
            expected_cost=result.expected_cost,
            lower_bound=result.lower_bound,
            document=result.policy,
            statistics={},
        )
        s.add(policy)
        s.flush()
        policy_id = policy.id
    for name in ("ASV-1", "ASV-2"):
        assert (
            client.post("/v1/boats", json={"name": name}, headers=h(tokens, "admin")).status_code
            == 201
        )
    made = client.post(
        "/v1/executions",
        json={"boat": "ASV-1", "policy_id": policy_id},
        headers=h(tokens, "operator"),
    )
    assert made.status_code == 201, made.text
    return made.json()["id"]


@pytest.mark.databases
def test_boat_posts_are_idempotent_and_limited_to_its_boat(setup, execution):
    client, tokens = setup
    url = f"/v1/executions/{execution}/states"
    first = client.post(url, json={"states": [state(0), state(1)]}, headers=h(tokens, "boat"))
    assert first.json() == {"stored": 2, "duplicates": 0}
    again = client.post(url, json={"states": [state(1), state(2)]}, headers=h(tokens, "boat"))
    assert again.json() == {"stored": 1, "duplicates": 1}  # a resend after a link drop
    assert (
        client.post(url, json={"states": [state(3)]}, headers=h(tokens, "other_boat")).status_code
        == 403
    )
    assert (
        client.post(url, json={"states": [state(3)]}, headers=h(tokens, "viewer")).status_code
        == 403
    )
    bad = client.post(url, json={"states": [state(3, lat=123)]}, headers=h(tokens, "boat"))
    assert bad.status_code == 422 and "lat" in bad.text
    history = client.get(f"{url}?after_seq=0", headers=h(tokens, "viewer")).json()
    assert [s["seq"] for s in history] == [1, 2]
    assert (
        client.get(f"/v1/executions/{execution}", headers=h(tokens, "viewer")).json()["last_seq"]
        == 2
    )


def test_websocket_replays_history_then_streams_live(setup, execution):
    client, tokens = setup
    url = f"/v1/executions/{execution}"
    client.post(f"{url}/states", json={"states": [state(10)]}, headers=h(tokens, "boat"))
    with client.websocket_connect(f"{url}/live?after_seq=2") as ws:
        ws.send_json({"token": tokens["viewer"]})
        assert ws.receive_json()["seq"] == 10  # what it missed
        client.post(f"{url}/states", json={"states": [state(11)]}, headers=h(tokens, "boat"))
        live = ws.receive_json()
        assert live["seq"] == 11 and live["timer_edge"] == "9-10"
    # Reconnecting after a Wi-Fi drop: catch up from the last seq seen.
    client.post(f"{url}/states", json={"states": [state(12)]}, headers=h(tokens, "boat"))
    with client.websocket_connect(f"{url}/live?after_seq=11") as ws:
        ws.send_json({"token": tokens["viewer"]})
        assert ws.receive_json()["seq"] == 12


def test_websocket_needs_a_token(setup, execution):
    client, _ = setup
    from starlette.websockets import WebSocketDisconnect

    with client.websocket_connect(f"/v1/executions/{execution}/live") as ws:
        ws.send_json({"token": "nope"})
        with pytest.raises(WebSocketDisconnect) as info:
            ws.receive_json()
    assert info.value.code == 4401


def test_operators_command_boats_and_boats_fetch_only_their_own(setup, execution):
    client, tokens = setup
    url = f"/v1/executions/{execution}/commands"
    refused = client.post(url, json={"command": "pause"}, headers=h(tokens, "planner"))
    assert refused.status_code == 403
    bad = client.post(url, json={"command": "sink"}, headers=h(tokens, "operator"))
    assert bad.status_code == 422 and "command" in bad.text
    sent = [
        client.post(url, json=body, headers=h(tokens, "operator"))
        for body in ({"command": "pause"}, {"command": "mark_blocked", "edge": "9-10"})
    ]
    assert [r.status_code for r in sent] == [201, 201]
    assert sent[0].json()["issued_by"] == "operator"
    mine = client.get(url, headers=h(tokens, "boat")).json()
    assert [(c["command"], c["edge"]) for c in mine] == [("pause", None), ("mark_blocked", "9-10")]
    later = client.get(url, params={"after_id": mine[0]["id"]}, headers=h(tokens, "boat")).json()
    assert [c["command"] for c in later] == ["mark_blocked"]
    assert client.get(url, headers=h(tokens, "other_boat")).status_code == 403


def test_a_command_naming_a_place_the_lake_lacks_is_refused(setup, execution):
    """ "Add target 99" was accepted and dropped on board without a word (issue 42, 12)."""
    client, tokens = setup
    url = f"/v1/executions/{execution}/commands"
    missing = client.post(
        url, json={"command": "add_target", "node": "99"}, headers=h(tokens, "operator")
    )
    assert missing.status_code == 422, missing.text
    assert "node '99' is not in this execution's lake graph (its nodes: 0, 1" in missing.text
    no_edge = client.post(
        url, json={"command": "mark_blocked", "edge": "0-3"}, headers=h(tokens, "operator")
    )
    assert no_edge.status_code == 422 and "edge '0-3' is not" in no_edge.text
    added = client.post(
        url, json={"command": "add_target", "node": "3"}, headers=h(tokens, "operator")
    )
    assert added.status_code == 201, added.text


def test_me_names_the_role_and_config_needs_no_token(setup):
    client, tokens = setup
    assert client.get("/v1/me", headers=h(tokens, "operator")).json() == {
        "role": "operator",
        "boat": None,
    }
    assert client.get("/v1/me", headers=h(tokens, "boat")).json()["boat"] == "ASV-1"
    assert client.get("/v1/me").status_code == 401
    config = client.get("/v1/config").json()
    assert config == {"public_read": False, "tile_url": None, "tile_attribution": ""}


def test_commands_are_signed_with_the_key_boats_pin(setup, execution):
    from shared.messages import OperatorCommand
    from shared.signing import CommandVerifier

    client, tokens = setup
    key = client.get("/v1/command-key").json()
    assert key["algorithm"] == "Ed25519"
    verifier = CommandVerifier(key["public_key"])
    url = f"/v1/executions/{execution}/commands"
    sent = OperatorCommand.model_validate(
        client.post(url, json={"command": "resume"}, headers=h(tokens, "operator")).json()
    )
    assert verifier.verify(sent)
    fetched = [
        OperatorCommand.model_validate(c) for c in client.get(url, headers=h(tokens, "boat")).json()
    ]
    assert all(verifier.verify(c) for c in fetched)
    forged = sent.model_copy(update={"command": "return_home"})
    assert not verifier.verify(forged)
    assert not verifier.verify(sent.model_copy(update={"signature": None}))


def test_a_boat_downloads_its_execution_package_and_checks_the_policy_hash(setup, execution):
    import json

    from shared.errors import PolicyError
    from shared.messages import ExecutionPackage

    client, tokens = setup
    response = client.get(f"/v1/executions/{execution}/package", headers=h(tokens, "boat"))
    assert response.status_code == 200, response.text
    package = ExecutionPackage.parse(response.content)  # what the boat runs on load
    mine = client.get(f"/v1/executions/{execution}", headers=h(tokens, "boat")).json()
    assert package.policy_sha256 == mine["policy_sha256"] == package.execution.policy_sha256
    tampered = response.json()
    tampered["policy"]["expected_cost"] += 1.0
    with pytest.raises(PolicyError, match="corrupt"):
        ExecutionPackage.parse(json.dumps(tampered))
    other = client.get(f"/v1/executions/{execution}/package", headers=h(tokens, "other_boat"))
    assert other.status_code == 403
