"""A boat that replans on board, end to end through the API: it sails the package the server
gave it, meets a blocked waterway, replans, and its states (as the REST uplink posts them)
leave the new policy on the server, mapped for the live page; an operator's add_target
reaches the boat signed, and the boat replans for it."""

from __future__ import annotations

import pytest

from onboard.executor.mission import MissionMap
from onboard.sim.run import Simulation
from onboard.sim.world import World
from server.api.security import TokenSpec, issue_tokens
from shared.geo import LocalFrame
from shared.messages import ExecutionPackage, ExecutionState, OperatorCommand
from shared.signing import CommandVerifier
from tests.fixtures.instances import placed, small_lake
from tests.fixtures.jobs import planner_client, wait

FRAME = LocalFrame(7.05, 46.2)


def _placed_lake():
    """The small lake_3 with every node on Earth (lon, lat), as a server's lake graph has."""
    return placed(small_lake(0.25), FRAME)


@pytest.fixture
def api(tmp_path):
    client, headers = planner_client(tmp_path, workers=1)
    tokens = issue_tokens(
        f"sqlite:///{tmp_path / 'voyageur.db'}",
        {
            "admin": TokenSpec("a", "admin"),
            "operator": TokenSpec("o", "operator"),
            "boat": TokenSpec("b", "boat", boat="ASV-1"),
        },
    )
    with client:
        as_ = {k: {"Authorization": f"Bearer {t}"} for k, t in tokens.items()}
        as_["planner"] = headers
        instance = client.post("/v1/instances", json=_placed_lake(), headers=headers).json()
        job = client.post("/v1/plan-jobs", json={"instance_id": instance["id"]}, headers=headers)
        policy_id = wait(client, headers, job.json()["id"])["result"]["policy_id"]
        client.post("/v1/boats", json={"name": "ASV-1"}, headers=as_["admin"])
        made = client.post(
            "/v1/executions",
            json={"boat": "ASV-1", "policy_id": policy_id},
            headers=as_["operator"],
        )
        assert made.status_code == 201, made.text
        yield client, as_, made.json()["id"]


def _boat(client, as_, execution, states):
    package = ExecutionPackage.model_validate(
        client.get(f"/v1/executions/{execution}/package", headers=as_["boat"]).json()
    )
    mission = MissionMap.from_package(package)
    world = World.sample(mission, 0, states=states)
    config = package.executor.overridden({"sample_hold_s": 5.0})
    return Simulation(package.policy, mission, world, config=config)


def _every(sim, steps, states):
    if sim.steps % steps == 0:
        states.append(sim.state())


def _post(client, as_, execution, states):
    for i in range(0, len(states), 200):  # batches, as the REST uplink sends them
        body = {"states": [s.model_dump(mode="json") for s in states[i : i + 200]]}
        posted = client.post(f"/v1/executions/{execution}/states", json=body, headers=as_["boat"])
        assert posted.status_code == 200, posted.text


def test_a_replan_on_board_reaches_the_server_mapped(api):
    client, as_, execution = api
    sim = _boat(client, as_, execution, {"0-8": False, "7-8": True})
    states: list[ExecutionState] = []
    sim.run(max_sim_s=6 * 3600, on_step=lambda s: _every(s, 40, states))
    states.append(sim.state())
    _post(client, as_, execution, states)
    _post(client, as_, execution, states[-30:])  # a resend after a link drop: no second row

    replans = client.get(f"/v1/executions/{execution}/replans", headers=as_["planner"])
    assert replans.status_code == 200, replans.text
    [replan] = replans.json()
    assert (replan["number"], replan["node"], replan["reason"]) == (
        1,
        "0",
        "0-8 found blocked (timer)",
    )
    assert replan["policy_sha256"] == states[-1].policy_sha256 == sim.executor.sha256
    assert replan["expected_cost_m"] == pytest.approx(
        sim.executor.memory.replans[0]["expected_cost_m"]
    )
    features = replan["branches"]["features"]
    assert features and all(f["properties"]["route"][0] == 0 for f in features)
    node0 = next(n for n in _placed_lake()["nodes"] if n["id"] == 0)
    assert features[0]["geometry"]["coordinates"][0] == pytest.approx([node0["lon"], node0["lat"]])
    assert sum(f["properties"]["probability"] for f in features) == pytest.approx(1.0)
    assert client.get("/v1/executions/999/replans", headers=as_["planner"]).status_code == 404


def test_an_operator_adds_a_target_and_the_boat_replans_for_it(api):
    client, as_, execution = api
    sim = _boat(client, as_, execution, {"7-8": True, "9-10": True, "5-6": True})
    for _ in range(600):
        sim.step()
    url = f"/v1/executions/{execution}/commands"
    missing = client.post(url, json={"command": "add_target"}, headers=as_["operator"])
    assert missing.status_code == 422 and "add_target needs the node" in missing.text
    sent = client.post(url, json={"command": "add_target", "node": "9"}, headers=as_["operator"])
    assert sent.status_code == 201, sent.text
    # The boat fetches it, checks the server's signature, and applies it.
    key = client.get("/v1/command-key", headers=as_["boat"]).json()["public_key"]
    [fetched] = client.get(f"{url}?after_id=0", headers=as_["boat"]).json()
    command = OperatorCommand.model_validate(fetched)
    assert command.node == "9" and CommandVerifier(key).verify(command)
    assert sim.executor.apply(command)
    outcome = sim.run(max_sim_s=6 * 3600)
    assert outcome.status == "done" and "9" in sim.executor.memory.visited
    _post(client, as_, execution, [sim.state()])
    [replan] = client.get(f"/v1/executions/{execution}/replans", headers=as_["planner"]).json()
    assert replan["reason"] == "target 9 added by an operator"
