"""pytest-benchmark timings of the planner; with benchmarks disabled (the default) each runs
once as a correctness check. `pytest --benchmark-enable -k benchmark` measures them."""

from __future__ import annotations

import pytest

from shared.planning.bench import compare_engines, run_bench, summarise
from shared.planning.generator import SuiteSpec, generate_instance, generate_suite
from shared.planning.solve import SolveStatus, solve
from tests.fixtures.instances import reference_cases

CASES = dict(reference_cases())


@pytest.mark.parametrize("name", ["lake_3", "lake_4", "sparse_2"])
def test_benchmark_reference_case(benchmark, name):
    case = CASES[name]
    result = benchmark(solve, case)
    assert result.expected_cost == pytest.approx(
        case["reference"]["optimal_expected_cost"], rel=1e-6
    )


@pytest.mark.parametrize(("targets", "edges"), [(6, 6), (8, 8)])
def test_benchmark_generated_lake(benchmark, targets, edges):
    instance = generate_instance(11, targets, edges)
    result = benchmark.pedantic(solve, args=(instance,), rounds=3, iterations=1)
    assert result.status is SolveStatus.EXACT


def test_the_bench_summary_splits_time_into_expansions_and_their_cost():
    suite = generate_suite(SuiteSpec(max_edges=3, max_targets=3, per_cell=1, seed=7))
    records = run_bench(suite, dp_max_edges=3)
    summary = summarise(records)
    assert summary["instances"] == len(suite) == summary["exact"]
    assert summary["dp_agree"] == summary["dp_checked"] == len(suite)
    for key in ("seconds", "expanded", "us_per_expansion"):
        spread = summary[key]
        assert spread["median"] <= spread["p90"] <= spread["p99"] <= spread["max"]
    per = [1e6 * r.search_seconds / r.expanded for r in records if r.expanded > 0]
    assert summary["us_per_expansion"]["max"] == pytest.approx(max(per))
    assert 0 < summary["search_share"]["max"] <= 1


def test_the_bench_compares_the_compiled_core_with_the_python_reference():
    suite = generate_suite(SuiteSpec(max_edges=4, max_targets=4, per_cell=1, seed=3))
    fast = run_bench(suite, dp=False)
    slow = run_bench(suite, engine="python", dp=False)
    assert {r.engine for r in fast} == {"compiled"}
    assert {r.engine for r in slow} == {"python"}
    comparison = compare_engines(fast, slow)
    assert comparison["both_exact"] == comparison["expected_costs_agree"] == len(suite)
    speedup = comparison["speedup"]
    assert speedup["min"] <= speedup["median"] <= speedup["max"]
    assert speedup["min"] <= speedup["geometric_mean"] <= speedup["max"]
