"""Batch studies: many instances, every method, in parallel local processes; tables and plots."""

from __future__ import annotations

import csv
import io
import multiprocessing as mp
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Literal

from pydantic import ConfigDict, Field

from server.lifetime import die_with_parent
from shared.inputs import StrictInput
from shared.planning.evaluate import INDEPENDENT, METHODS, study_row
from shared.planning.generator import SuiteSpec, generate_suite, water_level_scenarios

__all__ = ["StudySpec", "regret_csv", "regret_plot", "run_study", "suite_documents"]


class StudySpec(StrictInput):
    """A generated suite: every (targets, edges) size in range, `per_cell` seeds each."""

    model_config = ConfigDict(extra="forbid", strict=True)  # no true/false for a count

    min_edges: int = Field(1, ge=0, le=20)
    max_edges: int = Field(8, ge=1, le=20)
    min_targets: int = Field(2, ge=1, le=15)
    max_targets: int = Field(8, ge=1, le=15)
    per_cell: int = Field(2, ge=1, le=1000)
    seed: int = Field(7, description="the suite's seed: the same seed, the same suite")
    scenarios: Literal["none", "water-level"] = Field(
        "none",
        description="`water-level`: the straits of each lake correlated by its water level "
        "(low, normal, high), and the independent planner judged under that truth too",
    )


def suite_documents(spec: StudySpec) -> list[dict[str, Any]]:
    suite = generate_suite(SuiteSpec(**spec.model_dump(exclude={"scenarios"})))
    if spec.scenarios == "water-level":
        suite = [water_level_scenarios(instance) for instance in suite]
    return [instance.model_dump(mode="json", exclude_none=True) for instance in suite]


def run_study(
    documents: list[dict[str, Any]],
    *,
    processes: int = 2,
    time_limit_s: float | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Compare every method on every instance; rows come back in the instances' order."""
    rows: list[dict[str, Any]] = []
    if processes <= 1:
        for i, doc in enumerate(documents):
            rows.append(study_row(doc, time_limit_s))
            if progress is not None:
                progress(i + 1, len(documents))
        return rows
    # Pool workers die with the job process, so a cancelled or killed study leaves none.
    with ProcessPoolExecutor(
        processes,
        mp_context=mp.get_context("spawn"),
        initializer=die_with_parent,
        initargs=(os.getpid(),),
    ) as pool:
        limits = [time_limit_s] * len(documents)
        for i, row in enumerate(pool.map(study_row, documents, limits, chunksize=8)):
            rows.append(row)
            if progress is not None and (i % 20 == 0 or i + 1 == len(documents)):
                progress(i + 1, len(documents))
    return rows


def regret_csv(rows: list[dict[str, Any]]) -> str:
    out = io.StringIO()
    if rows:
        writer = csv.DictWriter(out, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return out.getvalue()


def regret_plot(rows: list[dict[str, Any]], out: Path) -> Path:
    """The seed paper's Fig. 8 view: average expected regret by number of targets."""
    from server.figures import plot_comparison  # Matplotlib, for this figure only

    methods = [*METHODS, *([INDEPENDENT] if rows and f"{INDEPENDENT}_regret" in rows[0] else [])]
    return plot_comparison(
        {m: [(int(r["targets"]), float(r[f"{m}_regret"])) for r in rows] for m in methods}, out
    )
