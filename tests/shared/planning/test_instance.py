"""Bad instances are refused with a message that names the field and the fix."""

from __future__ import annotations

import json

import pytest

from shared.errors import InstanceError, LimitError
from shared.planning.instance import Instance, load_instance
from shared.planning.problem import MAX_STOCHASTIC_EDGES, Problem
from shared.planning.solve import SolveStatus, solve


def doc(**changes):
    base = {
        "nodes": [{"id": 0}, {"id": 1}, {"id": 2}],
        "edges": [
            {"u": 0, "v": 1, "cost": 1.0, "p_block": 0.5},
            {"u": 0, "v": 2, "cost": 5.0},
            {"u": 2, "v": 1, "cost": 5.0},
        ],
        "start": 0,
        "targets": [1],
    }
    base.update(changes)
    return base


@pytest.mark.parametrize(
    ("changes", "expected"),
    [
        ({"edges": [{"u": 0, "v": 9, "cost": 1}]}, "edges[0].v: node 9 is not in nodes"),
        (
            {"edges": [{"u": 0, "v": 1, "cost": 1}, {"u": 1, "v": 0, "cost": 2}]},
            "edges[1]: duplicate edge between 1 and 0",
        ),
        ({"edges": [{"u": 1, "v": 1, "cost": 1}]}, "edges[0]: self-loop on node 1"),
        ({"edges": [{"u": 0, "v": 1, "cost": -1}]}, "edges[0].cost"),
        ({"edges": [{"u": 0, "v": 1, "cost": 1, "p_block": 1.0}]}, "edges[0].p_block"),
        ({"edges": [{"u": 0, "v": 1, "cost": 1, "p_block": -0.1}]}, "edges[0].p_block"),
        ({"start": 7}, "start: node 7 is not in nodes"),
        ({"targets": [0]}, "targets[0]: 0 is the start"),
        ({"targets": [1, 1]}, "targets[1]: 1 is listed twice"),
        ({"nodes": [{"id": 0}, {"id": 0}, {"id": 1}, {"id": 2}]}, "nodes[1].id: 0 appears twice"),
        (
            {"edges": [{"u": 0, "v": 1, "cost": 1, "blocked_cost": 3}]},
            "edges[0].blocked_cost: only a stochastic edge",
        ),
        ({"start": None}, "start"),
    ],
)
def test_bad_instance_names_the_field(changes, expected):
    with pytest.raises(InstanceError) as info:
        Instance.parse(doc(**changes))
    assert expected in str(info.value)
    assert "Traceback" not in str(info.value)


def test_solve_reports_invalid_input_instead_of_raising():
    result = solve(doc(start=7))
    assert result.status is SolveStatus.INVALID_INPUT
    assert "start: node 7 is not in nodes" in result.message


def test_unreachable_target_is_reported_and_dropped():
    d = doc(nodes=[{"id": 0}, {"id": 1}, {"id": 2}, {"id": "island"}], targets=[1, "island"])
    result = solve(d)
    assert result.status is SolveStatus.EXACT
    assert result.dropped_targets == ["island"]
    assert "island" in result.message
    assert result.expected_cost == pytest.approx(11.5)


def test_too_many_stochastic_edges_states_the_limit():
    k = MAX_STOCHASTIC_EDGES + 1
    d = {
        "nodes": [{"id": i} for i in range(k + 1)],
        "edges": [{"u": i, "v": i + 1, "cost": 1, "p_block": 0.5} for i in range(k)],
        "start": 0,
        "targets": [k],
    }
    with pytest.raises(LimitError, match=f"more than the solver's limit of {MAX_STOCHASTIC_EDGES}"):
        Problem(Instance.parse(d))
    result = solve(d)
    assert result.status is SolveStatus.INVALID_INPUT
    assert f"limit of {MAX_STOCHASTIC_EDGES}" in result.message


def test_string_ids_round_trip():
    d = {
        "nodes": [{"id": "dock"}, {"id": "bay", "x": 1.0, "y": 2.0}],
        "start": "dock",
        "edges": [{"u": "dock", "v": "bay", "cost": 3, "p_block": 0.2}],
        "targets": ["bay"],
        "name": "kept",
    }
    inst = Instance.parse(d)
    again = Instance.parse(inst.to_json())
    assert again == inst
    assert json.loads(inst.to_json())["name"] == "kept"


def test_load_instance_errors_name_the_file(tmp_path):
    with pytest.raises(InstanceError, match="no such instance file"):
        load_instance(tmp_path / "missing.json")
    broken = tmp_path / "broken.json"
    broken.write_text('{"nodes": [')
    with pytest.raises(InstanceError, match=r"broken.json: not valid JSON \(line 1"):
        load_instance(broken)
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps(doc(targets=[5])))
    with pytest.raises(InstanceError, match=r"wrong.json: .*targets\[0\]: node 5 is not in nodes"):
        load_instance(wrong)
