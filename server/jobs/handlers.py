"""What each kind of job does. A handler takes its kind's parameters (`server.jobs.params`),
computes (no database writes) and returns a function that stores its products, which the
queue runs inside the completing transaction."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, TypeVar

from sqlalchemy.orm import Session, sessionmaker

from server.db.models import (
    ImageryRun,
    Instance,
    LakeGraphRecord,
    LakeStudy,
    Mission,
    Policy,
    Study,
)
from server.jobs.params import (
    CompareParams,
    ImageryParams,
    JobParams,
    LakeParams,
    LakeStudyParams,
    MissionParams,
    PlanParams,
    SceneSearch,
    StudyParams,
)
from server.passages import evidence_for
from server.pipeline import build_lake_graph, fetch_water
from server.studies import run_study, suite_documents
from shared.planning.evaluate import compare, study_summary
from shared.planning.instance import Instance as PcctpInstance
from shared.planning.learning import learned_document
from shared.planning.solve import SolveResult, SolveStatus, solve

__all__ = ["HANDLERS", "Handler", "Progress"]

Progress = Callable[[float, str], None]
Store = Callable[[Session], dict[str, Any]]
P = TypeVar("P", bound=JobParams)


@dataclass(frozen=True)
class Handler(Generic[P]):
    """A kind of job: its parameters' model and what runs it."""

    params: type[P]
    run: Callable[[Session, P, Progress, int], Store]

    def __call__(
        self, session: Session, params: JobParams, progress: Progress, job_id: int
    ) -> Store:
        assert isinstance(params, self.params)
        return self.run(session, params, progress, job_id)


@dataclass
class _Solved:
    """A policy solved for a document: its one-line summary and the row that stores it."""

    result: SolveResult
    summary: dict[str, Any]

    @classmethod
    def solve(cls, document: dict[str, Any], parameters: dict[str, Any] | None) -> _Solved:
        result = solve(document, parameters=parameters or {})
        if result.status is SolveStatus.INVALID_INPUT or result.policy is None:
            raise ValueError(f"{result.status.value}: {result.message}")
        return cls(result, result.summary())

    def store(self, s: Session, instance_id: int, job_id: int) -> Policy:
        r = self.result
        assert r.statistics is not None
        policy = Policy(
            instance_id=instance_id,
            job_id=job_id,
            status=r.status.value,
            expected_cost=float(r.expected_cost or 0.0),
            lower_bound=float(r.lower_bound or 0.0),
            document=r.policy or {},
            statistics={**self.summary, **r.statistics.as_dict()},
        )
        s.add(policy)
        s.flush()
        return policy


def plan(session: Session, params: PlanParams, progress: Progress, job_id: int) -> Store:
    """Solve a stored instance with PCCTP-AO*; store the policy."""
    instance_id = params.instance_id
    instance = session.get(Instance, instance_id)
    if instance is None:
        raise LookupError(f"instance {instance_id} does not exist")
    document = dict(instance.document)
    session.close()  # nothing to hold open while solving
    progress(0.05, "solving")
    solved = _Solved.solve(document, params.parameters)

    def store(s: Session) -> dict[str, Any]:
        return {"policy_id": solved.store(s, instance_id, job_id).id, **solved.summary}

    return store


def study(session: Session, params: StudyParams, progress: Progress, job_id: int) -> Store:
    """Every method on a generated suite, in parallel local processes; store the table."""
    spec = params.suite
    session.close()
    documents = suite_documents(spec)
    progress(0.01, f"comparing {len(documents)} instances")
    rows = run_study(
        documents,
        processes=params.processes,
        time_limit_s=params.time_limit_s,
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


def lake_study(session: Session, params: LakeStudyParams, progress: Progress, job_id: int) -> Store:
    """The whole pipeline on every lake of a study, a task per lake (local processes, or the
    server's Dask cluster). Unlike other jobs it writes as it goes: each finished lake is
    committed at once (`server.lake_studies.store`), so a study that is killed resumes with
    the lakes it had not finished."""
    from server.lake_studies.outlines import select_lakes
    from server.lake_studies.results import study_summary
    from server.lake_studies.run import run_lakes
    from server.lake_studies.spec import LakeStudySpec
    from server.lake_studies.store import done_indices, read_lakes, record_lake

    study_id = params.lake_study_id
    study = session.get(LakeStudy, study_id)
    if study is None:
        raise LookupError(f"lake study {study_id} does not exist")
    spec = LakeStudySpec.model_validate(study.spec)
    folder, total = Path(study.folder), study.lakes_total
    done = done_indices(session, study_id)
    sessions = sessionmaker(session.get_bind(), expire_on_commit=False)
    session.close()
    todo = [lake for lake in select_lakes(spec) if lake.index not in done]
    finished = [len(done)]
    progress(
        len(done) / total,
        f"resuming: {len(done)} of {total} lakes done" if done else f"{total} lakes to study",
    )

    def on_lake(result: dict[str, Any]) -> None:
        record_lake(sessions, study_id, result)
        finished[0] += 1
        progress(
            finished[0] / total,
            f"{finished[0]} of {total} lakes; {result['name']}: {result['status']}",
        )

    run_lakes(
        todo, spec, folder, on_lake, processes=params.processes, scheduler=params.dask_scheduler
    )

    def store(s: Session) -> dict[str, Any]:
        summary = study_summary(read_lakes(s, study_id), total)
        row = s.get(LakeStudy, study_id)
        assert row is not None
        row.summary = summary
        return {
            "lake_study_id": study_id,
            **{k: summary[k] for k in ("lakes", "lakes_done", "lakes_failed", "instances")},
            "pcctp_lowest_everywhere": summary["pcctp_lowest_everywhere"],
            "lakes_resumed": len(done),  # finished by an earlier attempt, not redone
        }

    return store


def _fetch(search: SceneSearch, area: Any, folder: Path, progress: Progress) -> dict[str, Any]:
    return fetch_water(
        search.scene_query(area),
        folder,
        catalog=search.catalog,
        stac_url=search.stac_url,
        min_valid_fraction=search.min_valid_fraction,
        progress=progress,
    )


@dataclass
class _BuiltGraph:
    document: dict[str, Any]
    geojson: dict[str, Any]
    summary: dict[str, Any]
    folder: Path

    @classmethod
    def build(
        cls,
        water_folder: Path,
        out: Path,
        start: Sequence[float],
        targets: Sequence[Sequence[float]],
        options: dict[str, Any] | None,
    ) -> _BuiltGraph:
        built = build_lake_graph(
            water_folder / "water_probability.tif",
            (start[0], start[1]),
            [(t[0], t[1]) for t in targets],
            out,
            options,
            figure=False,
            cache_dir=water_folder / "graph-cache",
        )
        return cls(
            document=json.loads((out / "instance.json").read_text(encoding="utf-8")),
            geojson=json.loads((out / "graph.geojson").read_text(encoding="utf-8")),
            summary={k: v for k, v in built.items() if k != "files"},
            folder=out,
        )

    def learn(self, session: Session, strength: float, match_m: float) -> None:
        """Plan with what the boats found: each observed passage's probability becomes its
        posterior, in the instance and on the map (`p_block_satellite` keeps the imagery's)."""
        evidence = evidence_for(session, self.document, self.geojson, match_m)
        self.document = learned_document(self.document, evidence, strength)
        learnt = {
            frozenset((str(e["u"]), str(e["v"]))): e
            for e in self.document["edges"]
            if "p_block_satellite" in e
        }
        for feature in self.geojson["features"]:
            props = feature.get("properties", {})
            edge = learnt.get(frozenset((str(props.get("u")), str(props.get("v")))))
            if feature["geometry"]["type"] == "LineString" and edge is not None:
                props.update(
                    p_block=edge["p_block"],
                    p_block_satellite=edge["p_block_satellite"],
                    observations=edge["observations"],
                )
        self.summary = {**self.summary, "passages_learnt": len(learnt)}

    def store(
        self,
        s: Session,
        job_id: int,
        name: str,
        bounds: list[float],
        **links: int,
    ) -> LakeGraphRecord:
        instance = Instance.of_document(self.document, name)
        s.add(instance)
        s.flush()
        record = LakeGraphRecord(
            job_id=job_id,
            instance_id=instance.id,
            geojson=self.geojson,
            bounds=bounds,
            folder=str(self.folder),
            summary=self.summary,
            **links,
        )
        s.add(record)
        s.flush()
        return record


def imagery(session: Session, params: ImageryParams, progress: Progress, job_id: int) -> Store:
    """Fetch an area's scenes; store its water probability and map overlays as a run."""
    session.close()
    folder = params.folder
    fetched = _fetch(params, params.area, folder, progress)
    summary = {k: fetched[k] for k in ("scenes_found", "scenes_used", "dropped", "seconds")}

    def store(s: Session) -> dict[str, Any]:
        run = ImageryRun(
            area_id=params.area_id,
            job_id=job_id,
            query=params.model_dump(mode="json", include=set(SceneSearch.model_fields)),
            folder=str(folder),
            overlays=fetched["overlays"],
            summary={**summary, "scenes": fetched["scenes"], "grid": fetched["grid"]},
        )
        s.add(run)
        s.flush()
        return {"imagery_run_id": run.id, **summary, "dropped": len(fetched["dropped"])}

    return store


def lake(session: Session, params: LakeParams, progress: Progress, job_id: int) -> Store:
    """Fetch scenes for an area, mask water, build the lake graph; store instance and graph."""
    session.close()
    folder = params.folder
    fetched = _fetch(params, params.area, folder, lambda f, m: progress(0.8 * f, m))
    progress(0.85, "building the lake graph")
    graph = _BuiltGraph.build(folder, folder, params.start, params.targets, params.graph)
    summary = {
        "scenes_used": fetched["scenes_used"],
        "dropped": len(fetched["dropped"]),
        **graph.summary,
    }

    def store(s: Session) -> dict[str, Any]:
        name = params.name or f"lake job {job_id}"
        record = graph.store(s, job_id, name, fetched["overlays"]["water"]["bounds"])
        return {"graph_id": record.id, "instance_id": record.instance_id, **summary}

    return store


def mission(session: Session, params: MissionParams, progress: Progress, job_id: int) -> Store:
    """A mission on an imagery run: build its lake graph, solve it; store graph and policy."""
    row = session.get(Mission, params.mission_id)
    run = session.get(ImageryRun, params.imagery_run_id)
    if row is None or run is None:
        raise LookupError("the mission or its imagery run no longer exists")
    name = row.name or f"mission {row.id}"
    start, targets = list(row.start), [list(t) for t in row.targets]
    graph_options, solver_options = dict(row.graph_options), dict(row.solver_options)
    run_folder, bounds = Path(run.folder), run.overlays["water"]["bounds"]
    session.close()
    progress(0.02, "building the lake graph")
    out = run_folder / "graphs" / f"job-{job_id}"
    graph = _BuiltGraph.build(run_folder, out, start, targets, graph_options)
    if params.prior_strength is not None:
        graph.learn(session, params.prior_strength, params.passage_match_m)
        session.close()
    progress(0.3, f"solving ({graph.summary['edges']} edges, {graph.summary['nodes']} nodes)")
    solved = _Solved.solve(graph.document, solver_options)

    def store(s: Session) -> dict[str, Any]:
        record = graph.store(
            s,
            job_id,
            name,
            bounds,
            imagery_run_id=params.imagery_run_id,
            mission_id=params.mission_id,
        )
        policy = solved.store(s, record.instance_id, job_id)
        return {
            "graph_id": record.id,
            "instance_id": record.instance_id,
            "policy_id": policy.id,
            "graph": graph.summary,
            **solved.summary,
        }

    return store


def compare_methods(
    session: Session, params: CompareParams, progress: Progress, job_id: int
) -> Store:
    """Every method on one stored instance; the comparison is the job's result."""
    instance = session.get(Instance, params.instance_id)
    if instance is None:
        raise LookupError(f"instance {params.instance_id} does not exist")
    document = dict(instance.document)
    session.close()
    progress(0.05, "comparing")
    summary = compare(PcctpInstance.parse(document), time_limit_s=params.time_limit_s).summary()
    return lambda s: summary


HANDLERS: dict[str, Handler[Any]] = {
    "plan": Handler(PlanParams, plan),
    "study": Handler(StudyParams, study),
    "lake_study": Handler(LakeStudyParams, lake_study),
    "lake": Handler(LakeParams, lake),
    "imagery": Handler(ImageryParams, imagery),
    "mission": Handler(MissionParams, mission),
    "compare": Handler(CompareParams, compare_methods),
}
