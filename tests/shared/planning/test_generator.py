"""The benchmark generator is seeded, sized as asked, and shaped like a lake graph."""

from __future__ import annotations

from shared.planning.generator import SuiteSpec, generate_instance, generate_suite
from shared.planning.problem import Problem


def test_same_seed_same_instance():
    assert generate_instance(7, 5, 4) == generate_instance(7, 5, 4)
    assert generate_instance(7, 5, 4) != generate_instance(8, 5, 4)


def test_sizes_and_reachability():
    for seed in range(20):
        inst = generate_instance(seed, 6, 5)
        assert len(inst.targets) == 6
        assert len(inst.stochastic_edges) == 5
        problem = Problem(inst)
        # Every target is reachable when the pinch points are open.
        assert problem.dropped_targets == []


def test_suite_covers_the_grid():
    spec = SuiteSpec(max_edges=3, max_targets=4, per_cell=2)
    suite = generate_suite(spec)
    assert len(suite) == spec.size == 3 * 3 * 2
    sizes = {(len(i.targets), len(i.stochastic_edges)) for i in suite}
    assert sizes == {(t, k) for t in range(2, 5) for k in range(1, 4)}
    assert SuiteSpec().size >= 200
