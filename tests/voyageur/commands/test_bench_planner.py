"""`voyageur bench planner`: the compiled core against the Python reference, on the generated
suite or on a folder of the user's own instances."""

from __future__ import annotations

import json

from shared.planning.generator import generate_instance
from tests.fixtures.cli import voyageur


def test_the_bench_on_a_folder_of_instances_compares_both_engines(tmp_path):
    folder = tmp_path / "lakes"
    for n, (seed, targets, edges) in enumerate([(1, 4, 3), (2, 5, 4), (3, 3, 2)]):
        place = folder / f"set-{n}"
        place.mkdir(parents=True)
        document = generate_instance(seed, targets, edges).model_dump(mode="json")
        (place / "instance.json").write_text(json.dumps(document))
    (folder / "set-0" / "policy.json").write_text(json.dumps({"root": {"path": [0]}}))
    out = tmp_path / "bench"
    run = voyageur("bench", "planner", "--instances", str(folder), "--out-dir", str(out))
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    assert summary["instances"] == summary["exact"] == 3  # the policy file is not an instance
    assert summary["engine"] == "compiled"
    reference = summary["python_reference"]
    assert reference["both_exact"] == reference["expected_costs_agree"] == 3
    names = {r["name"] for r in json.loads((out / "records.json").read_text())}
    assert names == {f"set-{n}/instance.json" for n in range(3)}
    assert {r["engine"] for r in json.loads((out / "python_records.json").read_text())} == {
        "python"
    }


def test_a_folder_without_instances_is_refused_in_words(tmp_path):
    (tmp_path / "notes.json").write_text("[1, 2]")
    run = voyageur("bench", "planner", "--instances", str(tmp_path), "--no-reference")
    assert run.returncode != 0
    assert "no PCCTP instance files" in run.stderr
