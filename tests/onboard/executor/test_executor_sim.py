"""The policy executor sailing whole missions in the simulator: every world, a restart mid-edge,
poor GPS at an edge's end, operator commands."""

from __future__ import annotations

import json
import math

import pytest

from onboard.executor.arrival import Fix
from onboard.executor.mission import MissionMap, pair
from onboard.executor.state import StateStore
from onboard.sim.run import Simulation, simulate
from onboard.sim.world import DegradedZone, World
from shared.errors import PolicyError
from shared.geo import LocalFrame
from shared.messages import ExecutorParameters, OperatorCommand
from shared.planning.instance import Instance
from shared.planning.policy import Policy, WorldOutcome, world_outcomes
from shared.planning.solve import solve
from tests.fixtures.instances import small_lake

QUICK = ExecutorParameters(sample_hold_s=5.0)


@pytest.fixture(scope="module")
def lake():
    """The shared lake_3 at a quarter of its size (a 7 km mission, not 29 km): the same
    policy, its straits still minutes of sailing."""
    document = small_lake(0.25)
    return document, solve(document).policy


def _sim(policy, *args, **kwargs):
    return Simulation(Policy.parse(policy), *args, **kwargs)


def _planned(policy, open_edges, mission, world=None):
    """The nodes the policy visits in a world, and the metres between them (a blocked attempt
    costs the way to the blockage and back)."""
    decision, route, metres = policy["root"], [str(policy["root"]["path"][0])], 0.0
    while True:
        for a, b in zip(decision["path"], decision["path"][1:], strict=False):
            route.append(str(b))
            metres += mission.leg_length(a, b)
        if "attempt" not in decision:
            return route, metres
        a, b = decision["attempt"]
        if frozenset((a, b)) in open_edges:
            metres += mission.leg_length(a, b)
            route.append(str(b))
            decision = decision["if_traversable"]
        else:
            if world is not None:  # straight legs: to the obstacle's edge and back
                o = min(world.obstacles, key=lambda o: _off_leg(o, mission.leg(a, b)))
                metres += 2 * (math.dist(mission.nodes[str(a)], (o.x, o.y)) - o.radius_m)
            decision = decision["if_blocked"]  # back where it began: no new arrival


def _off_leg(obstacle, leg):
    (ax, ay), (bx, by) = leg[0], leg[-1]
    return abs((bx - ax) * (ay - obstacle.y) - (ax - obstacle.x) * (by - ay)) / math.dist(
        leg[0], leg[-1]
    )


def _states(open_edges, instance):
    return {pair(e.u, e.v): frozenset((e.u, e.v)) in open_edges for e in instance.stochastic_edges}


def test_every_branch_ends_home_with_every_reachable_target_and_true_findings(lake):
    document, policy = lake
    instance = Instance.parse(document)
    mission = MissionMap.build(Instance.parse(document))
    # One world per branch of the policy (the likeliest), since worlds of a branch sail alike.
    likeliest: dict[tuple[str, ...], WorldOutcome] = {}
    for world in world_outcomes(instance, Policy.model_validate(policy)):
        route = tuple(_planned(policy, world.open_edges, mission)[0])
        if route not in likeliest or world.probability > likeliest[route].probability:
            likeliest[route] = world
    assert len(likeliest) == 4
    for route, world in likeliest.items():
        states = _states(world.open_edges, instance)
        out = simulate(Policy.parse(policy), instance, states=states, config=QUICK)
        assert out.status == "done", out.as_dict()
        assert out.targets_visited == out.targets_reachable
        assert out.findings_correct, out.edges
        # The boat sails the branch the policy planned for this world, give or take the
        # corners it cuts and the wobble of following a noisy GPS.
        assert tuple(out.route) == route
        sailed = World.sample(mission, 0, states=states)
        metres = _planned(policy, world.open_edges, mission, sailed)[1]
        assert out.distance_m == pytest.approx(metres, rel=0.1)


def _attempting(sim: Simulation) -> bool:
    memory = sim.executor.memory
    return memory.phase == "attempt" and memory.timer_used_s > 60


def test_a_restart_mid_edge_resumes_at_the_same_decision_with_its_timer(tmp_path, lake):
    document, policy = lake
    mission = MissionMap.build(Instance.parse(document))
    world = World.sample(mission, seed=5)
    store = StateStore(tmp_path / "execution.json")
    first = _sim(policy, mission, world, seed=5, config=QUICK, store=store)
    for _ in range(200_000):
        if _attempting(first):
            break
        first.step()
    else:
        raise AssertionError("the boat never spent a minute on an attempt")
    for _ in range(7):  # a few fixes after the last transition: periodic saves only
        first.step()
    saved = json.loads((tmp_path / "execution.json").read_text())
    # kill -9: nothing but the file survives. A new process starts where the boat lies.
    second = _sim(policy, mission, world, seed=6, config=QUICK, store=store, boat=first.boat)
    memory = second.executor.memory
    assert second.executor.resumed
    assert memory.outcomes == saved["outcomes"] and memory.phase == "attempt"
    assert memory.timer_used_s == pytest.approx(saved["timer_used_s"])
    assert memory.timer_used_s > 50  # the last periodic save, at most a second back
    out = second.run()
    assert out.status == "done" and out.targets_visited == out.targets_reachable
    assert out.findings_correct


def test_a_state_file_of_another_policy_is_refused(tmp_path, lake):
    document, policy = lake
    mission = MissionMap.build(Instance.parse(document))
    store = StateStore(tmp_path / "execution.json")
    _sim(policy, mission, World.sample(mission, 0), store=store)
    other = json.loads(json.dumps(policy))
    other["expected_cost"] = 1.0
    with pytest.raises(PolicyError, match="another policy"):
        _sim(other, mission, World.sample(mission, 0), store=store)


SHORTCUT = {
    "nodes": [
        {"id": 0, "x": 0.0, "y": 0.0},
        {"id": 1, "x": 100.0, "y": 0.0},
        {"id": 2, "x": 50.0, "y": -150.0},
    ],
    "edges": [
        {"u": 0, "v": 1, "cost": 100.0, "p_block": 0.3},
        {"u": 0, "v": 2, "cost": 158.1},
        {"u": 2, "v": 1, "cost": 158.1},
    ],
    "start": 0,
    "targets": [1],
}


def _solved(document):
    policy = solve(document).policy
    assert policy is not None
    return policy


def test_poor_gps_at_an_edge_end_is_not_a_false_timeout():
    policy = _solved(SHORTCUT)
    assert policy["root"]["attempt"] == [0, 1]
    trees = DegradedZone(100.0, 0.0, radius_m=30.0, sigma_m=8.0, quality=1, hdop=9.0)
    # A timer as tight as it gets: 100 m at 1 m/s, no margin; GPS is poor for the last 30 m,
    # so no single fix there can be trusted to say the boat has arrived.
    config = ExecutorParameters(timer_factor=1.0, timer_margin_s=0.0, sample_hold_s=0.0)
    mission = MissionMap.build(Instance.parse(SHORTCUT))
    world = World.sample(mission, 0, states={"0-1": True}, degraded=[trees])
    sim = _sim(policy, mission, world, seed=3, config=config)
    out = sim.run(max_sim_s=3600)
    assert out.edges["0-1"]["found"] == "traversable" and out.status == "done", out.as_dict()
    assert out.sim_time_s > 100  # longer than the timer: only the good fixes' time counted


def test_the_timer_counts_only_good_fixes():
    policy = _solved(SHORTCUT)
    mission = MissionMap.build(Instance.parse(SHORTCUT))
    executor = _sim(policy, mission, World.sample(mission, 0)).executor
    assert executor.memory.phase == "attempt"
    good, poor, none = Fix(10, 0, 1, 1.0), Fix(10, 0, 1, 9.0), Fix(10, 0, 0, 1.0)
    for t, fix in enumerate([good, good, poor, poor, none, none, good]):
        executor.update(fix, float(t))
    # Only the second between the good fixes at t=0 and t=1: the time up to t=6 was covered
    # by poor fixes and none, and the good fix at t=6 follows no good one.
    assert executor.memory.timer_used_s == pytest.approx(1.0)


def test_operator_commands_pause_mark_blocked_and_send_the_boat_home(lake):
    document, policy = lake
    mission = MissionMap.build(Instance.parse(document), frame=LocalFrame(7.0, 46.0))
    world = World.sample(
        mission, seed=1, states={k: True for k in mission.p_block if mission.p_block[k] > 0}
    )
    sim = _sim(policy, mission, world, config=QUICK)
    for _ in range(300):
        sim.step()

    def command(i, name, edge=None):
        return OperatorCommand(
            id=i, execution_id=1, command=name, edge=edge, issued_at="2026-06-01T10:00:00Z"
        )

    assert sim.executor.apply(command(1, "pause"))
    here = (sim.boat.x, sim.boat.y)
    for _ in range(300):
        sim.step()
    assert abs(sim.boat.x - here[0]) + abs(sim.boat.y - here[1]) < 5.0  # holds station
    assert not sim.executor.apply(command(1, "pause"))  # a resend is applied once
    sim.executor.apply(command(2, "resume"))
    while sim.executor.memory.phase != "attempt":
        sim.step()
    said = sim.executor.state(sim.last_fix, "2026-06-01T10:00:00Z")
    attempted = said.timer_edge
    assert attempted is not None
    assert said.last_command_id == 2, "the state acknowledges the commands applied"
    sim.executor.apply(command(3, "mark_blocked"))
    assert str(sim.executor.memory.phase) == "return"
    assert sim.executor.memory.edge_states[attempted] == "blocked"
    sim.executor.apply(command(4, "return_home"))
    out = sim.run()
    assert out.status == "done" and sim.executor.memory.node == mission.start
