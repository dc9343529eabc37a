"""`voyageur sim run|table|bench` on the shared reference lakes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.fixtures import FIXTURES
from tests.fixtures.cli import voyageur
from tests.fixtures.instances import small_lake

LAKE = FIXTURES / "pcctp" / "lake_3.json"


@pytest.fixture
def quarter_lake(tmp_path):
    """lake_3 at a quarter of its size: the same straits and policy, a quarter of the sailing."""
    path = tmp_path / "lake_3_quarter.json"
    path.write_text(json.dumps(small_lake(0.25)))
    return path


def test_sim_run_prints_the_outcome_and_draws_the_track(tmp_path, quarter_lake):
    result = voyageur(
        "sim", "run", "--instance", str(quarter_lake), "--blocked", "7-8", "--out", str(tmp_path)
    )
    assert result.returncode == 0, result.stderr
    outcome = json.loads(result.stdout)
    assert outcome["status"] == "done" and outcome["findings_correct"]
    assert outcome["edges"]["7-8"] == {"truth": "blocked", "found": "blocked", "by": "timer"}
    # The follower stops short of what closes the strait: the timer decides, nothing is hit.
    assert outcome["collisions"] == outcome["obstacle_contacts"] == 0
    assert Path(outcome["picture"]).read_bytes()[:4] == b"\x89PNG"


def test_sim_run_names_edges_it_cannot_force(tmp_path):
    result = voyageur("sim", "run", "--instance", str(LAKE), "--open", "0-1")
    assert result.returncode == 2 and "edge 0-1: a sure waterway is open already" in result.stderr
    result = voyageur("sim", "run", "--instance", str(LAKE), "--blocked", "0-77")
    assert result.returncode == 2 and "edge 0-77: not an edge of the instance" in result.stderr


def test_a_sure_waterway_blocked_in_the_simulator_makes_the_boat_replan(tmp_path, quarter_lake):
    result = voyageur(
        *("sim", "run", "--instance", str(quarter_lake), "--blocked", "0-8"),
        *("--hold-s", "5", "--out", str(tmp_path)),
    )
    assert result.returncode == 0, result.stderr
    outcome = json.loads(result.stdout)
    assert outcome["status"] == "done" and outcome["targets_visited"] == 4
    assert outcome["edges"]["0-8"] == {"truth": "blocked", "found": "blocked", "by": "timer"}
    [replan] = outcome["replans"]
    assert replan["node"] == "0" and replan["reason"] == "0-8 found blocked (timer)"


def test_sim_table_writes_one_row_per_seed(tmp_path, quarter_lake):
    result = voyageur(
        *("sim", "table", "--instance", str(quarter_lake), "--runs", "2"),
        *("--hold-s", "0", "--out", str(tmp_path)),
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["runs"] == 2 and summary["success_rate"] == 1.0
    # The policy's promise beside what the boat sailed: the fixture's costs are its geometry.
    assert summary["expected_cost_km"] > 0 and summary["mean_distance_standard_error_km"] >= 0
    assert "warnings" not in summary, summary["warnings"]
    rows = (tmp_path / "missions.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[0].startswith("seed,world,status,targets")
    assert "interventions" not in rows[0], "nothing in the simulator intervenes"


def test_costs_that_disagree_with_the_geometry_are_warned_about(tmp_path):
    """The shared lake_3 case priced its straits at 0.3 of their straight length: plan solve
    and sim run say so, naming the edge."""
    document = json.loads(LAKE.read_text())
    for edge in document["edges"]:
        if {edge["u"], edge["v"]} == {9, 10}:
            edge["cost"] = 1759.0
    cheap = tmp_path / "cheap.json"
    cheap.write_text(json.dumps(document))
    solved = voyageur("plan", "solve", str(cheap))
    assert solved.returncode == 0, solved.stderr
    assert "edge 9-10 costs 1,759 m but its nodes are 5,863 m apart" in solved.stderr
    assert len(json.loads(solved.stdout)["warnings"]) == 1
    sailed = voyageur("sim", "run", "--instance", str(cheap), "--out", str(tmp_path))
    assert sailed.returncode == 0, sailed.stderr
    assert "edge 9-10 costs 1,759 m but the boat sails 5,863 m" in sailed.stderr
