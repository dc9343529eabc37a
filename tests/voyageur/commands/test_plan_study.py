"""`voyageur plan study`: the regret table and plot over a small suite."""

from __future__ import annotations

import csv
import json

from tests.fixtures.cli import voyageur


def test_study_writes_regret_table_and_plot(tmp_path):
    run = voyageur(
        "plan",
        "study",
        "--per-cell",
        "1",
        "--max-edges",
        "2",
        "--max-targets",
        "3",
        "--out-dir",
        str(tmp_path),
    )
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    assert summary["instances"] == 4
    rows = list(csv.DictReader((tmp_path / "regret.csv").open()))
    assert len(rows) == 4
    for row in rows:
        # PCCTP is optimal: never more regret than a baseline.
        for method in ("greedy", "tsp", "cr"):
            assert float(row["pcctp_cost"]) <= float(row[f"{method}_cost"]) + 1e-6
    assert (tmp_path / "regret_by_targets.png").stat().st_size > 1000


def test_a_correlated_study_judges_the_independent_planner_under_the_truth(tmp_path):
    """With --scenarios water-level every plan is judged under the water-level mixture;
    planning for it is optimal there, so ignoring the correlation never costs less."""
    run = voyageur(
        "plan",
        "study",
        "--per-cell",
        "2",
        "--max-edges",
        "5",
        "--max-targets",
        "5",
        "--scenarios",
        "water-level",
        "--out-dir",
        str(tmp_path),
    )
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    assert summary["exact"] == summary["instances"] == 40
    assert summary["pcctp_mean_regret"] <= summary["pcctp_independent_mean_regret"]
    rows = list(csv.DictReader((tmp_path / "regret.csv").open()))
    for row in rows:
        assert float(row["pcctp_cost"]) <= float(row["pcctp_independent_cost"]) + 1e-6
    # On some lake of this suite a dry strait changes the plan.
    assert any(float(r["pcctp_independent_cost"]) > float(r["pcctp_cost"]) + 1 for r in rows)


def test_an_unknown_scenario_kind_is_refused_with_the_choices(tmp_path):
    run = voyageur("plan", "study", "--scenarios", "wind", "--out-dir", str(tmp_path))
    assert run.returncode == 2
    assert "choose none or water-level" in run.stderr
