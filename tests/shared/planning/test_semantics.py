"""The exchange format's semantics on graphs small enough to check by hand."""

from __future__ import annotations

import pytest

from shared.errors import PolicyError
from shared.planning.instance import Instance
from shared.planning.policy import Policy, policy_statistics, walk
from shared.planning.solve import SolveStatus, solve


def toy(**edge_changes):
    shortcut = {"u": 0, "v": 1, "cost": 1.0, "p_block": 0.5, **edge_changes}
    return Instance.parse(
        {
            "nodes": [{"id": 0}, {"id": 1}, {"id": 2}],
            "edges": [shortcut, {"u": 0, "v": 2, "cost": 5.0}, {"u": 2, "v": 1, "cost": 5.0}],
            "start": 0,
            "targets": [1],
        }
    )


def test_format_example_policy():
    """FORMAT.md's example: try the shortcut; if blocked, go round both ways."""
    result = solve(toy())
    assert result.policy == {
        "expected_cost": 11.5,
        "root": {
            "path": [0],
            "attempt": [0, 1],
            "if_traversable": {"path": [1, 0]},
            "if_blocked": {"path": [0, 2, 1, 2, 0]},
        },
    }


def test_blocked_cost_is_charged_and_leaves_robot_in_place():
    # Attempt costs 4 when blocked: 0.5 * 2 + 0.5 * (4 + 20) = 13 > 20? no: still worth it.
    result = solve(toy(blocked_cost=4.0))
    assert result.expected_cost == pytest.approx(0.5 * 2 + 0.5 * (4 + 20))
    # With an expensive failure the robot should not try at all: 20 for the way round.
    result = solve(toy(blocked_cost=40.0))
    assert result.expected_cost == pytest.approx(20.0)
    assert result.policy is not None and "attempt" not in result.policy["root"]


def test_known_traversable_edge_is_used_without_attempt_and_return_may_use_it():
    # After crossing the shortcut the robot comes back over it: path [1, 0] in the subtree.
    result = solve(toy())
    assert result.policy is not None
    assert result.policy["root"]["if_traversable"]["path"] == [1, 0]


def test_passing_through_a_target_visits_it():
    inst = Instance.parse(
        {
            "nodes": [{"id": i} for i in range(3)],
            "edges": [{"u": 0, "v": 1, "cost": 1}, {"u": 1, "v": 2, "cost": 1}],
            "start": 0,
            "targets": [1, 2],
        }
    )
    result = solve(inst)
    assert result.expected_cost == pytest.approx(4.0)
    assert result.policy is not None and result.policy["root"]["path"] == [0, 1, 2, 1, 0]


def test_target_behind_a_blocked_edge_is_skipped_after_the_attempt():
    inst = Instance.parse(
        {
            "nodes": [{"id": i} for i in range(3)],
            "edges": [{"u": 0, "v": 1, "cost": 3}, {"u": 1, "v": 2, "cost": 2, "p_block": 0.25}],
            "start": 0,
            "targets": [2],
        }
    )
    result = solve(inst)
    # Always go to 1 and try; open: 2 + 2 back; blocked: 2 paid, then home.
    assert result.expected_cost == pytest.approx(3 + 0.75 * 4 + 0.25 * 2 + 3)
    assert result.statistics is not None
    assert result.statistics.contingencies == 2
    assert result.statistics.depth == 1
    probs = sorted(b.probability for b in result.statistics.branches)
    assert probs == pytest.approx([0.25, 0.75])


def test_no_targets_means_stay_home():
    inst = Instance.parse(
        {
            "nodes": [{"id": 0}, {"id": 1}],
            "start": 0,
            "targets": [],
            "edges": [{"u": 0, "v": 1, "cost": 2, "p_block": 0.5}],
        }
    )
    result = solve(inst)
    assert result.status is SolveStatus.EXACT
    assert result.expected_cost == 0.0
    assert result.policy == {"expected_cost": 0.0, "root": {"path": [0]}}


def test_walker_rejects_illegal_policies():
    inst = toy()
    uses_unknown = Policy.model_validate({"expected_cost": 2, "root": {"path": [0, 1, 0]}})
    with pytest.raises(PolicyError, match="before it is known traversable"):
        walk(inst, uses_unknown, {frozenset((0, 1))})
    skips_target = Policy.model_validate({"expected_cost": 0, "root": {"path": [0]}})
    with pytest.raises(PolicyError, match="reachable targets unvisited"):
        walk(inst, skips_target, set())
    not_home = Policy.model_validate({"expected_cost": 5, "root": {"path": [0, 2]}})
    with pytest.raises(PolicyError, match="not at the start"):
        walk(inst, not_home, set())


def test_policy_shape_is_validated():
    with pytest.raises(PolicyError, match="needs if_traversable and if_blocked"):
        Policy.parse({"expected_cost": 1, "root": {"path": [0], "attempt": [0, 1]}})
    with pytest.raises(PolicyError, match="the path ends at 2"):
        Policy.parse(
            {
                "expected_cost": 1,
                "root": {
                    "path": [0, 2],
                    "attempt": [0, 1],
                    "if_traversable": {"path": [1]},
                    "if_blocked": {"path": [0]},
                },
            }
        )


def test_statistics_of_the_example():
    result = solve(toy())
    assert result.policy is not None
    stats = policy_statistics(toy(), Policy.model_validate(result.policy))
    assert (stats.contingencies, stats.depth) == (2, 1)
    assert stats.expected_cost == pytest.approx(11.5)
    assert {b.cost for b in stats.branches} == {2.0, 21.0}


def test_replan_from_mid_mission_state():
    # The robot found the shortcut blocked and stands at 0: go round, 20.
    result = solve(
        toy(), start_state={"current": 0, "edge_states": [{"u": 0, "v": 1, "state": "blocked"}]}
    )
    assert result.expected_cost == pytest.approx(20.0)
    # It crossed and sampled 1: come back over the now-known edge, 1.
    result = solve(
        toy(),
        start_state={
            "current": 1,
            "visited": [1],
            "edge_states": [{"u": 1, "v": 0, "state": "traversable"}],
        },
    )
    assert result.expected_cost == pytest.approx(1.0)
    assert result.policy is not None and result.policy["root"]["path"] == [1, 0]


def test_bad_start_states():
    assert solve(toy(), start_state={"current": 9}).status is SolveStatus.INVALID_INPUT
    bad_edge = solve(
        toy(), start_state={"current": 0, "edge_states": [{"u": 0, "v": 2, "state": "blocked"}]}
    )
    assert bad_edge.status is SolveStatus.INVALID_INPUT
    assert "not a stochastic edge" in bad_edge.message
    # At 1 with the shortcut unknown and no way home: infeasible, not a crash.
    island = Instance.parse(
        {
            "nodes": [{"id": 0}, {"id": 1}],
            "start": 0,
            "targets": [1],
            "edges": [{"u": 0, "v": 1, "cost": 1, "p_block": 0.5}],
        }
    )
    stuck = solve(island, start_state={"current": 1, "visited": [1]})
    assert stuck.status is SolveStatus.INFEASIBLE
    assert "no known way back" in stuck.message
