"""Replanning on board: a waterway the plan took as open turns out blocked, or an operator adds
a target underway; the boat replans from where it is with the shared solver, survives a kill
in the middle of it, and says what it did in its state."""

from __future__ import annotations

import pytest

from onboard.executor.mission import MissionMap, pair
from onboard.executor.state import StateStore
from onboard.sim.run import Simulation, sim_clock_utc
from onboard.sim.world import World
from shared.geo import LocalFrame
from shared.messages import ExecutionState, ExecutorParameters, OperatorCommand
from shared.planning.instance import Instance
from shared.planning.policy import Policy, policy_sha256
from shared.planning.solve import solve
from tests.fixtures.instances import small_lake

QUICK = ExecutorParameters(sample_hold_s=5.0)
SURE_FIRST_LEG = "0-8"  # the policy's first leg, a waterway with no blocking probability
OPEN = {"7-8": True, "9-10": True, "5-6": True, "2-7": True, "5-8": True}


@pytest.fixture(scope="module")
def lake():
    document = small_lake(0.25)
    policy = solve(document).policy
    assert policy is not None and policy["root"]["path"][:2] == [0, 8]
    return document, policy


def _sim(lake, states, store=None, config=QUICK):
    document, policy = lake
    mission = MissionMap.build(Instance.parse(document), frame=LocalFrame(7.05, 46.2))
    world = World.sample(mission, 0, states=states)
    return Simulation(Policy.parse(policy), mission, world, config=config, store=store)


def test_a_sure_waterway_found_blocked_is_sailed_round_not_waited_at(lake):
    sim = _sim(lake, {**OPEN, SURE_FIRST_LEG: False})
    outcome = sim.run(max_sim_s=6 * 3600)
    # With sure_leg_factor 0 (never give up on a sure leg, as before) it waits there for ever.
    assert outcome.status == "done", outcome.as_dict()
    assert outcome.targets_visited == outcome.targets_reachable == 4
    assert outcome.edges[SURE_FIRST_LEG]["found"] == "blocked"
    assert outcome.edges[SURE_FIRST_LEG]["by"] == "timer"
    mem = sim.executor.memory
    assert [(r["node"], r["reason"], r["status"]) for r in mem.replans] == [
        ("0", "0-8 found blocked (timer)", "exact")
    ]
    # The new policy starts where the boat turned back, and never uses the blocked leg.
    assert sim.executor.policy.root.path[0] == 0
    legs = [pair(a, b) for a, b in zip(mem.route, mem.route[1:], strict=False)]
    assert SURE_FIRST_LEG not in legs and mem.route[:3] == ["0", "9", "8"], mem.route
    assert mem.policy is not None and policy_sha256(sim.executor.policy) == sim.executor.sha256


def test_the_state_names_the_new_policy_and_carries_it_to_the_server(lake):
    sim = _sim(lake, {**OPEN, SURE_FIRST_LEG: False})
    states: list[ExecutionState] = []
    sim.run(max_sim_s=6 * 3600, on_step=lambda s: _every(s, 50, states))
    package = policy_sha256(Policy.parse(lake[1]))
    before = [s for s in states if s.replan is None]
    after = [(s, s.replan) for s in states if s.replan is not None]
    assert before and after and all(s.policy_sha256 == package for s in before)
    assert {s.policy_sha256 for s, _ in after} == {sim.executor.sha256} != {package}
    carrying = [r.policy for _, r in after if r.policy is not None]
    assert 1 <= len(carrying) <= 10 and after[0][1].policy is not None
    assert Policy.model_validate(carrying[0]) == sim.executor.policy
    state, report = after[-1]
    assert report.number == 1 and report.node == "0" and (report.expected_cost_m or 0) > 0
    assert state.edge_states[SURE_FIRST_LEG] == "blocked"
    assert "replanned 1x, last at 0: 0-8 found blocked" in state.health["executor"]


def _every(sim, steps, states):
    if sim.steps % steps == 0:
        states.append(sim.state())


def test_a_kill_after_the_replan_resumes_on_the_new_policy(lake, tmp_path):
    store = StateStore(tmp_path / "execution.json")
    sim = _sim(lake, {**OPEN, SURE_FIRST_LEG: False}, store)
    while not sim.executor.memory.replans and sim.t < 6 * 3600:
        sim.step()
    for _ in range(300):  # under way on the new policy
        sim.step()
    replanned = sim.executor.sha256
    # kill -9: a new executor from the file alone, the boat where it was.
    again = _sim(lake, {**OPEN, SURE_FIRST_LEG: False}, store)
    again.boat, again.t = sim.boat, sim.t
    assert again.executor.resumed and again.executor.sha256 == replanned
    outcome = again.run(max_sim_s=8 * 3600)
    assert outcome.status == "done" and outcome.targets_visited == 4


def test_an_operator_adds_a_target_underway(lake):
    sim = _sim(lake, OPEN)
    for _ in range(600):
        sim.step()
    command = OperatorCommand(
        id=1, execution_id=1, command="add_target", node="9", issued_at=sim_clock_utc(sim.t)
    )
    assert sim.executor.apply(command)
    assert sim.executor.memory.pending_replan == "target 9 added by an operator"
    outcome = sim.run(max_sim_s=6 * 3600)
    assert outcome.status == "done"
    mem = sim.executor.memory
    assert "9" in mem.visited and len(mem.visited) == 5
    assert [r["reason"] for r in mem.replans] == ["target 9 added by an operator"]
    assert sim.state().added_targets == ["9"]


def test_a_target_that_is_no_node_is_refused(lake):
    sim = _sim(lake, OPEN)
    for bad in ("99", "1", "0"):  # no such node, a target already, the start
        command = OperatorCommand(
            id=int(bad) + 1,
            execution_id=1,
            command="add_target",
            node=bad,
            issued_at=sim_clock_utc(0),
        )
        sim.executor.apply(command)
    assert sim.executor.memory.added_targets == [] and sim.executor.memory.pending_replan is None


def test_a_blocked_waterway_on_the_way_home_sends_the_boat_another_way(lake):
    """Homing finishes the leg being sailed first (0 to 8 here), and that leg is blocked:
    the boat turns back to 0 and goes home from there, with no solver."""
    sim = _sim(lake, {**OPEN, SURE_FIRST_LEG: False})
    for _ in range(600):
        sim.step()
    assert sim.executor.battery_low("test: battery")
    assert sim.executor.memory.homing_route == ["0", "8", "0"]
    outcome = sim.run(max_sim_s=6 * 3600)
    assert outcome.status == "done"
    mem = sim.executor.memory
    assert (
        mem.edge_states[SURE_FIRST_LEG] == "blocked"
        and mem.edge_evidence[SURE_FIRST_LEG] == "timer"
    )
    assert mem.route == ["0"] and not mem.replans  # never reached 8; home needs no solver


def test_with_no_way_home_left_the_boat_never_sails_the_waterway_just_marked_blocked():
    """Out to target 2 and back the same way; on the way back an operator marks 0-1 blocked.
    At 1 the replan finds no way home (INFEASIBLE). The boat once went home from its old
    path's next leg, 1 to 0, over the waterway it had just been told was blocked."""
    document = {
        "nodes": [
            {"id": 0, "x": 0.0, "y": 0.0},
            {"id": 1, "x": 100.0, "y": 0.0},
            {"id": 2, "x": 200.0, "y": 0.0},
        ],
        "edges": [{"u": 0, "v": 1, "cost": 100.0}, {"u": 1, "v": 2, "cost": 100.0}],
        "start": 0,
        "targets": [2],
    }
    policy = solve(document).policy
    assert policy is not None and policy["root"]["path"] == [0, 1, 2, 1, 0]
    mission = MissionMap.build(Instance.parse(document), frame=LocalFrame(7.05, 46.2))
    sim = Simulation(Policy.parse(policy), mission, World.sample(mission, 0), config=QUICK)
    while "2" not in sim.executor.memory.visited or sim.executor.memory.phase == "hold":
        sim.step()
    command = OperatorCommand(
        id=1, execution_id=1, command="mark_blocked", edge="0-1", issued_at=sim_clock_utc(sim.t)
    )
    assert sim.executor.apply(command)
    sim.run(max_sim_s=3600)
    mem = sim.executor.memory
    assert [r["status"] for r in mem.replans] == ["infeasible"]
    assert mem.route == ["0", "1", "2", "1"], mem.route  # stays at 1, never over 0-1
