"""`voyageur lake study`: the whole pipeline over the bundled outlines, resumed on its folder."""

from __future__ import annotations

import csv
import json

from tests.fixtures.cli import voyageur

SMALL = ("--target-sets", "2", "--max-targets", "4", "--scenes", "6", "--workers", "1")


def test_a_study_writes_its_table_figure_and_map_and_resumes(tmp_path):
    run = voyageur("lake", "study", "--out-dir", str(tmp_path), "--max-lakes", "1", *SMALL)
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    assert summary["lakes_done"] == 1 and summary["instances"] == 2
    rows = list(csv.DictReader((tmp_path / "study.csv").open()))
    assert [(r["lake"], r["targets"]) for r in rows] == [("Berg Lakes", "2"), ("Berg Lakes", "4")]
    for row in rows:
        for method in ("greedy", "tsp", "cr"):
            assert float(row["pcctp_cost_m"]) <= float(row[f"{method}_cost_m"]) + 1e-6
    assert (tmp_path / "study.png").stat().st_size > 10_000
    assert "1/1" in run.stderr  # the progress bar, counted in lakes

    # Run again on the folder: the finished lake is read back, not studied again.
    first = (tmp_path / "lakes" / "lake-0000.json").stat().st_mtime_ns
    again = voyageur("lake", "study", "--out-dir", str(tmp_path), "--max-lakes", "1", *SMALL)
    assert again.returncode == 0 and json.loads(again.stdout)["instances"] == 2
    assert (tmp_path / "lakes" / "lake-0000.json").stat().st_mtime_ns == first


def test_other_settings_on_a_study_folder_are_refused_in_words(tmp_path):
    voyageur("lake", "study", "--out-dir", str(tmp_path), "--max-lakes", "1", *SMALL)
    run = voyageur("lake", "study", "--out-dir", str(tmp_path), "--max-lakes", "2", *SMALL)
    assert run.returncode == 2
    assert "holds a study with other settings" in run.stderr


def test_bad_outlines_are_refused_in_words(tmp_path):
    lakes = tmp_path / "points.geojson"
    feature = {"type": "Feature", "geometry": {"type": "Point", "coordinates": [7, 46]}}
    lakes.write_text(json.dumps({"type": "FeatureCollection", "features": [feature]}))
    run = voyageur("lake", "study", "--out-dir", str(tmp_path / "s"), "--lakes", str(lakes))
    assert run.returncode == 2
    assert "feature 0 is a Point, not a polygon" in run.stderr
    run = voyageur(
        "lake",
        "study",
        "--out-dir",
        str(tmp_path / "s"),
        "--min-targets",
        "9",
        "--max-targets",
        "3",
    )
    assert run.returncode == 2 and "min_targets 9 is above max_targets 3" in run.stderr
