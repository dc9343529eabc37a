"""pytest-benchmark timings of the planner; with benchmarks disabled (the default) each runs
once as a correctness check. `pytest --benchmark-enable -k benchmark` measures them."""

from __future__ import annotations

import pytest

from shared.planning.generator import generate_instance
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
