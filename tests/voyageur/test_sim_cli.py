"""`voyageur sim run|table|bench` on the shared reference lakes."""

from __future__ import annotations

import json
from pathlib import Path

from tests.voyageur.test_cli import voyageur

LAKE = Path(__file__).resolve().parents[1] / "fixtures" / "pcctp" / "lake_3.json"


def test_sim_run_prints_the_outcome_and_draws_the_track(tmp_path):
    result = voyageur(
        "sim", "run", "--instance", str(LAKE), "--blocked", "9-10", "--out", str(tmp_path)
    )
    assert result.returncode == 0, result.stderr
    outcome = json.loads(result.stdout)
    assert outcome["status"] == "done" and outcome["findings_correct"]
    assert outcome["edges"]["10-9"] == {"truth": "blocked", "found": "blocked"}
    assert Path(outcome["picture"]).read_bytes()[:4] == b"\x89PNG"


def test_sim_run_names_an_edge_that_is_not_stochastic(tmp_path):
    result = voyageur("sim", "run", "--instance", str(LAKE), "--open", "0-1")
    assert result.returncode == 2 and "edge 0-1: not a stochastic edge" in result.stderr


def test_sim_table_writes_one_row_per_seed(tmp_path):
    result = voyageur(
        *("sim", "table", "--instance", str(LAKE), "--runs", "2"),
        *("--hold", "0", "--out", str(tmp_path)),
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["runs"] == 2 and summary["success_rate"] == 1.0
    rows = (tmp_path / "missions.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[0].startswith("seed,world,status,targets")
