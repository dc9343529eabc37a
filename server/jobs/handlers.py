"""What each kind of job does. A handler computes (no database writes) and returns a
function that stores its products, which the queue runs inside the completing transaction."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session

from server.db.models import Instance, LakeGraphRecord, Policy, Study
from server.graph.figure import water_overlay
from server.imagery.rasters import read_probability
from server.imagery.stac import SceneQuery, seasonal_windows
from server.pipeline import build_lake_graph, fetch_water
from server.studies import StudySpec, run_study, suite_documents
from shared.planning.evaluate import compare, study_summary
from shared.planning.instance import Instance as PcctpInstance
from shared.planning.solve import SolveStatus, solve

__all__ = ["HANDLERS", "Handler", "Progress"]

Progress = Callable[[float, str], None]
Store = Callable[[Session], dict[str, Any]]
Handler = Callable[[Session, dict[str, Any], Progress, int], Store]


def plan(session: Session, params: dict[str, Any], progress: Progress, job_id: int) -> Store:
    """Solve a stored instance with PCCTP-AO*; store the policy."""
    instance_id = int(params["instance_id"])
    instance = session.get(Instance, instance_id)
    if instance is None:
        raise LookupError(f"instance {instance_id} does not exist")
    document = dict(instance.document)
    session.close()  # nothing to hold open while solving
    progress(0.05, "solving")
    result = solve(document, parameters=params.get("parameters") or {})
    if result.status is SolveStatus.INVALID_INPUT or result.policy is None:
        raise ValueError(f"{result.status.value}: {result.message}")
    summary = result.summary()
    assert result.statistics is not None and result.expected_cost is not None
    statistics = {**summary, **result.statistics.as_dict()}

    def store(s: Session) -> dict[str, Any]:
        policy = Policy(
            instance_id=instance_id,
            job_id=job_id,
            status=result.status.value,
            expected_cost=float(result.expected_cost or 0.0),
            lower_bound=float(result.lower_bound or 0.0),
            document=result.policy or {},
            statistics=statistics,
        )
        s.add(policy)
        s.flush()
        return {"policy_id": policy.id, **summary}

    return store


def study(session: Session, params: dict[str, Any], progress: Progress, job_id: int) -> Store:
    """Every method on a generated suite, in parallel local processes; store the table."""
    spec = StudySpec.model_validate(params["suite"])
    session.close()
    documents = suite_documents(spec)
    progress(0.01, f"comparing {len(documents)} instances")
    rows = run_study(
        documents,
        processes=int(params.get("processes", 2)),
        time_limit_s=params.get("time_limit_s"),
        progress=lambda done, total: progress(done / total, f"{done} of {total} instances"),
    )
    summary = study_summary(rows)

    def store(s: Session) -> dict[str, Any]:
        row = Study(job_id=job_id, spec=spec.model_dump(), rows=rows, summary=summary)
        s.add(row)
        s.flush()
        return {
            "study_id": row.id,
            **{k: v for k, v in summary.items() if k != "mean_regret_by_targets"},
        }

    return store


def lake(session: Session, params: dict[str, Any], progress: Progress, job_id: int) -> Store:
    """Fetch scenes for an area, mask water, build the lake graph; store instance and graph."""
    session.close()
    folder = Path(params["folder"])
    query = SceneQuery(
        aoi=params["area"],
        windows=seasonal_windows(params["years"], params["month"], params["day"], params["days"]),
        max_cloud_cover=params["max_cloud_cover"],
    )
    fetched = fetch_water(
        query,
        folder,
        catalog=params.get("catalog"),
        stac_url=params.get("stac_url"),
        min_valid_fraction=params["min_valid_fraction"],
        progress=lambda f, m: progress(0.8 * f, m),
    )
    progress(0.85, "building the lake graph")
    built = build_lake_graph(
        folder / "water_probability.tif",
        tuple(params["start"]),
        [tuple(t) for t in params["targets"]],
        folder,
        params.get("graph"),
    )
    probability, grid = read_probability(folder / "water_probability.tif")
    water_overlay(probability, folder / "water_overlay.png")
    document = json.loads((folder / "instance.json").read_text(encoding="utf-8"))
    geojson = json.loads((folder / "graph.geojson").read_text(encoding="utf-8"))
    summary = {
        "scenes_used": fetched["scenes_used"],
        "dropped": len(fetched["dropped"]),
        **{k: v for k, v in built.items() if k != "files"},
    }

    def store(s: Session) -> dict[str, Any]:
        instance = Instance(
            name=str(params.get("name") or f"lake job {job_id}"),
            document=document,
            targets=len(document["targets"]),
            stochastic_edges=sum(1 for e in document["edges"] if e.get("p_block", 0) > 0),
        )
        s.add(instance)
        s.flush()
        record = LakeGraphRecord(
            job_id=job_id,
            instance_id=instance.id,
            geojson=geojson,
            bounds=list(grid.wgs84_bounds()),
            folder=str(folder),
            summary=summary,
        )
        s.add(record)
        s.flush()
        return {"graph_id": record.id, "instance_id": instance.id, **summary}

    return store


def compare_methods(
    session: Session, params: dict[str, Any], progress: Progress, job_id: int
) -> Store:
    """Every method on one stored instance; the comparison is the job's result."""
    instance = session.get(Instance, int(params["instance_id"]))
    if instance is None:
        raise LookupError(f"instance {params['instance_id']} does not exist")
    document = dict(instance.document)
    session.close()
    progress(0.05, "comparing")
    summary = compare(
        PcctpInstance.parse(document), time_limit_s=params.get("time_limit_s")
    ).summary()
    return lambda s: summary


HANDLERS: dict[str, Handler] = {
    "plan": plan,
    "study": study,
    "lake": lake,
    "compare": compare_methods,
}
