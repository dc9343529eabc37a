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
