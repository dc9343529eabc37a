"""Whole missions sailed by the local stack: a rock the satellite never saw on a sure leg,
and a blocked strait whose wall the stack must not slip round (the executor's timer finds
it blocked and the boat takes the other way)."""

from __future__ import annotations

from onboard.executor.mission import MissionMap
from onboard.sim.run import Simulation
from onboard.sim.world import Obstacle, World
from shared.messages import ExecutorParameters
from shared.planning.instance import Instance
from shared.planning.policy import Policy
from shared.planning.solve import solve

INSTANCE = {
    "name": "two_targets",
    "nodes": [
        {"id": 0, "x": 0.0, "y": 0.0},
        {"id": 1, "x": 80.0, "y": 0.0},
        {"id": 2, "x": 80.0, "y": 60.0},
    ],
    "edges": [
        {"u": 0, "v": 1, "cost": 80.0},
        {"u": 1, "v": 2, "cost": 60.0, "p_block": 0.3},
        {"u": 0, "v": 2, "cost": 100.0},
    ],
    "start": 0,
    "targets": [1, 2],
}
ROCK = Obstacle(40.0, 0.4, 2.0, "rock")


def _sail(local_stack: bool) -> dict:
    policy = solve(INSTANCE).policy
    assert policy is not None
    mission = MissionMap.build(Instance.parse(INSTANCE))
    world = World.sample(mission, 0, states={"1-2": False}, walls=local_stack)
    world.obstacles.append(ROCK)
    sim = Simulation(
        Policy.parse(policy),
        mission,
        world,
        seed=3,
        config=ExecutorParameters(sample_hold_s=2.0),
        local_stack=local_stack,
    )
    return sim.run(max_sim_s=1200.0).as_dict()


def test_the_local_stack_sails_round_the_rock_and_finds_the_strait_blocked() -> None:
    outcome = _sail(local_stack=True)
    assert outcome["status"] == "done", outcome
    assert outcome["collisions"] == 0, outcome
    assert outcome["targets_visited"] == outcome["targets_reachable"] == 2
    edge = outcome["edges"]["1-2"]
    assert (edge["truth"], edge["found"]) == ("blocked", "blocked"), outcome
    assert edge["by"] in ("timer", "stuck"), edge
    assert outcome["route"][0] == "0" and outcome["route"][-1] == "0"


def test_the_path_follower_runs_onto_the_same_rock() -> None:
    outcome = _sail(local_stack=False)
    assert outcome["collisions"] >= 1, "the follower cannot see what the satellite missed"
