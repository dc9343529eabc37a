"""The planner benchmark: solve a seeded suite, check exactness, summarise the timings."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from shared.planning.dp import exhaustive_expected_cost
from shared.planning.instance import Instance
from shared.planning.solve import solve

__all__ = ["BenchRecord", "compare_engines", "run_bench", "summarise"]


@dataclass(frozen=True)
class BenchRecord:
    name: str
    targets: int
    stochastic_edges: int
    status: str
    expected_cost: float
    lower_bound: float
    seconds: float
    seconds_max: float
    expanded: int
    nodes: int
    dp_expected_cost: float | None
    dp_seconds: float | None
    engine: str = "compiled"
    search_seconds: float = 0.0
    """Of `seconds`, the search itself (tables, problem and policy writing excluded)."""

    @property
    def matches_dp(self) -> bool | None:
        if self.dp_expected_cost is None:
            return None
        return abs(self.expected_cost - self.dp_expected_cost) <= 1e-6 * max(
            1.0, self.dp_expected_cost
        )


def run_bench(
    suite: Iterable[Instance],
    *,
    time_limit_s: float | None = None,
    dp_max_edges: int = 5,
    dp_max_targets: int = 6,
    repeats: int = 1,
    engine: str = "auto",
    dp: bool = True,
    progress: Callable[[BenchRecord], None] | None = None,
) -> list[BenchRecord]:
    """Solve every instance (single thread); cross-check small ones with exhaustive DP.

    With `repeats` > 1 each instance is solved that many times and its fastest run is
    recorded (`seconds`), with the slowest (`seconds_max`) as the spread: on a shared machine
    the minimum is the repeatable figure.
    """
    records = []
    for instance in suite:
        runs = [
            solve(instance, time_limit_s=time_limit_s, parameters={"engine": engine})
            for _ in range(repeats)
        ]
        result = min(runs, key=lambda r: r.seconds)
        assert result.expected_cost is not None and result.lower_bound is not None
        k, t = len(instance.stochastic_edges), len(instance.targets)
        dp_cost = dp_seconds = None
        if dp and k <= dp_max_edges and t <= dp_max_targets:
            began = time.perf_counter()
            dp_cost = exhaustive_expected_cost(instance)
            dp_seconds = time.perf_counter() - began
        record = BenchRecord(
            name=str(getattr(instance, "name", "")),
            targets=t,
            stochastic_edges=k,
            status=result.status.value,
            expected_cost=result.expected_cost,
            lower_bound=result.lower_bound,
            seconds=result.seconds,
            seconds_max=max(r.seconds for r in runs),
            expanded=result.search.expanded,
            nodes=result.search.nodes,
            dp_expected_cost=dp_cost,
            dp_seconds=dp_seconds,
            engine=result.search.engine,
            search_seconds=result.search.seconds,
        )
        records.append(record)
        if progress is not None:
            progress(record)
    return records


def _spread(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    return {
        "median": float(np.median(a)),
        "p90": float(np.percentile(a, 90)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
        "mean": float(a.mean()),
        "stdev": float(statistics.pstdev(values)) if len(values) > 1 else 0.0,
    }


def summarise(records: list[BenchRecord]) -> dict[str, Any]:
    """Timing percentiles (median, p90, p99, max), expansions and the time per expansion,
    exactness against DP, and per-size medians."""
    checked = [r for r in records if r.matches_dp is not None]
    by_size: dict[str, list[float]] = {}
    for r in records:
        by_size.setdefault(f"t{r.targets}_k{r.stochastic_edges}", []).append(r.seconds)
    dp_times = [r.dp_seconds for r in checked if r.dp_seconds is not None]
    return {
        "instances": len(records),
        "exact": sum(r.status == "exact" for r in records),
        "seconds": _spread([r.seconds for r in records]),
        "expanded": _spread([float(r.expanded) for r in records]),
        # Where the time goes: search effort (expansions) or the cost of each.
        "us_per_expansion": _spread(
            [1e6 * r.search_seconds / r.expanded for r in records if r.expanded > 0] or [0.0]
        ),
        "search_share": _spread([r.search_seconds / r.seconds for r in records if r.seconds]),
        "dp_checked": len(checked),
        "dp_agree": sum(bool(r.matches_dp) for r in checked),
        "dp_seconds_median": float(np.median(dp_times)) if dp_times else None,
        "search_seconds_median_on_dp_set": (
            float(np.median([r.seconds for r in checked])) if checked else None
        ),
        "worst": [asdict(r) for r in sorted(records, key=lambda r: -r.seconds)[:5]],
        "median_seconds_by_size": {k: float(np.median(v)) for k, v in sorted(by_size.items())},
    }


def compare_engines(fast: list[BenchRecord], reference: list[BenchRecord]) -> dict[str, Any]:
    """The compiled search against the Python reference on the same suite: speed-up per
    instance (geometric mean, median, least) and whether the expected costs agree."""
    pairs = [(f, r) for f, r in zip(fast, reference, strict=True) if f.seconds > 0]
    ratios = np.array([r.seconds / f.seconds for f, r in pairs])
    both_exact = [(f, r) for f, r in pairs if f.status == r.status == "exact"]
    agree = sum(
        abs(f.expected_cost - r.expected_cost) <= 1e-6 * max(1.0, r.expected_cost)
        for f, r in both_exact
    )
    return {
        "reference": summarise(reference)["seconds"],
        "speedup": {
            "geometric_mean": float(np.exp(np.log(ratios).mean())),
            "median": float(np.median(ratios)),
            "min": float(ratios.min()),
            "max": float(ratios.max()),
        },
        "both_exact": len(both_exact),
        "expected_costs_agree": agree,
    }
