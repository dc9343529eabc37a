"""Instances, plan and comparison jobs, policies and their branches: the HTTP routes."""

import json
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi import Path as PathParam
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response
from sqlalchemy.orm import Session

from server.api.checks import ERROR_RESPONSES, CheckedRoute
from server.api.deps import (
    Credentials,
    Planner,
    QueueDep,
    RowId,
    SessionDep,
    SettingsDep,
    Viewer,
    authorize,
    unprocessable,
)
from server.api.jobs import enqueued
from server.api.limits import at_most
from server.api.schemas import (
    ComparisonJobIn,
    InstanceOut,
    JobOut,
    PassageOut,
    PlanJobIn,
    PolicyOut,
)
from server.branches import BranchRoute, branch_routes, branches_geojson
from server.db.engine import session_scope
from server.exports import qgc_plan
from server.jobs.params import CompareParams, PlanParams
from server.passages import passages_report
from server.planning import service
from shared.planning.geometry import cost_warnings
from shared.planning.instance import Instance as PcctpInstance
from shared.planning.instance import misnamed_nodes
from shared.planning.policy import Policy as Policy_

__all__ = ["router"]

router = APIRouter(prefix="/v1", route_class=CheckedRoute, responses=ERROR_RESPONSES)
MAX_NAME = 200  # the names' column width


@router.post("/instances", status_code=201, response_model=InstanceOut)
def create_instance(
    body: PcctpInstance, session: SessionDep, settings: SettingsDep, _: Planner
) -> InstanceOut:
    targets, edges = len(body.targets), len(body.stochastic_edges)
    if why := misnamed_nodes(body):
        raise unprocessable("nodes", why)
    if targets > settings.max_targets:
        raise unprocessable("targets", f"{targets} targets; the limit is {settings.max_targets}")
    if edges > settings.max_stochastic_edges:
        raise unprocessable(
            "edges", f"{edges} stochastic edges; the limit is {settings.max_stochastic_edges}"
        )
    name = getattr(body, "name", "") or ""
    if not isinstance(name, str) or len(name) > MAX_NAME:
        raise unprocessable("name", f"give the instance a name of at most {MAX_NAME} characters")
    document = body.model_dump(mode="json", exclude_none=True)
    row = service.add_instance(session, name, document, targets, edges)
    return InstanceOut(
        id=row.id,
        name=row.name,
        targets=targets,
        stochastic_edges=edges,
        created_at=row.created_at,
        warnings=cost_warnings(body),
    )


@router.get("/instances/{instance_id}", response_model=InstanceOut)
def get_instance(instance_id: RowId, session: SessionDep, _: Viewer) -> InstanceOut:
    row = service.instance(session, instance_id)
    return InstanceOut(
        id=row.id,
        name=row.name,
        targets=row.targets,
        stochastic_edges=row.stochastic_edges,
        created_at=row.created_at,
        document=row.document,
        warnings=cost_warnings(PcctpInstance.model_validate(row.document)),
    )


@router.get("/instances/{instance_id}/passages", response_model=list[PassageOut])
def get_passages(
    instance_id: RowId, session: SessionDep, settings: SettingsDep, _: Viewer
) -> list[PassageOut]:
    """The instance's uncertain passages with the boats' evidence: every observation that
    matches one (by place, on any lake graph of the same lake), and its Beta posterior."""
    row = service.instance(session, instance_id)
    strength = settings.prior_strength
    return [
        PassageOut(**p, prior_strength=strength)
        for p in passages_report(session, row, strength, settings.passage_match_m)
    ]


@router.post("/plan-jobs", status_code=202, response_model=JobOut)
def create_plan_job(
    body: PlanJobIn, session: SessionDep, q: QueueDep, settings: SettingsDep, _: Planner
) -> JobOut:
    if not service.instance_exists(session, body.instance_id):
        raise unprocessable("instance_id", f"instance {body.instance_id} does not exist")
    at_most(body.time_limit_s, settings, "max_job_seconds", "time_limit_s")
    at_most(body.parameters.time_limit_s, settings, "max_job_seconds", "parameters.time_limit_s")
    params = PlanParams(
        instance_id=body.instance_id, parameters=body.parameters.model_dump(exclude_none=True)
    )
    job_id = q.enqueue(params, time_limit_s=body.time_limit_s, session=session)
    return enqueued(session, job_id)


@router.post("/comparison-jobs", status_code=202, response_model=JobOut)
def create_comparison_job(
    body: ComparisonJobIn, session: SessionDep, q: QueueDep, settings: SettingsDep, _: Planner
) -> JobOut:
    """PCCTP against greedy, TSP and cyclic routing on one instance, evaluated exactly."""
    if not service.instance_exists(session, body.instance_id):
        raise unprocessable("instance_id", f"instance {body.instance_id} does not exist")
    at_most(body.time_limit_s, settings, "max_job_seconds", "time_limit_s")
    job_id = q.enqueue(
        CompareParams(instance_id=body.instance_id, time_limit_s=body.time_limit_s), session=session
    )
    return enqueued(session, job_id)


def _routes(session: Session, policy_id: int) -> tuple[PcctpInstance, list[BranchRoute]]:
    policy, instance, graph = service.policy_sources(session, policy_id)
    parsed = PcctpInstance.parse(instance.document)
    try:
        routes = branch_routes(
            parsed,
            Policy_.model_validate(policy.document),
            graph.geojson if graph is not None else None,
        )
    except ValueError as exc:
        raise HTTPException(409, str(exc)) from None
    return parsed, routes


@router.get("/policies/{policy_id}/branches.geojson")
def get_policy_branches(policy_id: RowId, session: SessionDep, _: Viewer) -> dict[str, Any]:
    """Every branch of the policy as a geotagged route: index, probability, cost, outcomes."""
    routes = _routes(session, policy_id)[1]
    return branches_geojson(routes)


@router.get("/policies/{policy_id}/branches/{index}/qgc.plan")
def get_branch_qgc_plan(
    policy_id: RowId,
    index: Annotated[int, PathParam(ge=0, le=1_000_000, description="the branch's index")],
    session: SessionDep,
    _: Viewer,
    hold_s: Annotated[float, Query(ge=0, le=86_400, description="sampling hold")] = 60.0,
    tolerance_m: Annotated[float, Query(gt=0, le=100)] = 2.0,
) -> Response:
    """One branch as a QGroundControl mission file, for boats that run ArduPilot."""
    parsed, routes = _routes(session, policy_id)
    if index >= len(routes):
        raise HTTPException(
            404, f"policy {policy_id} has {len(routes)} branches, numbered 0 to {len(routes) - 1}"
        )
    plan = qgc_plan(parsed, routes[index], hold_s=hold_s, tolerance_m=tolerance_m)
    return Response(
        json.dumps(plan, indent=2),
        media_type="application/json",
        headers={
            "Content-Disposition": f'attachment; filename="policy-{policy_id}-branch-{index}.plan"'
        },
    )


@router.get("/policies/{policy_id}", response_model=PolicyOut)
async def get_policy(policy_id: RowId, request: Request, credentials: Credentials) -> Response:
    """A stored policy. Policies never change once written, so their JSON is cached."""
    await authorize(request, credentials, "viewer")
    cache: dict[int, bytes] = request.app.state.policy_cache
    body = cache.get(policy_id)
    if body is None:
        sessions = request.app.state.sessions

        def load() -> bytes:
            with session_scope(sessions) as session:
                policy = service.policy(session, policy_id)  # NotFound: 404
                out = PolicyOut.model_validate(policy, from_attributes=True)
                graph = service.graph_of(session, policy.instance_id)
                out.graph_id = graph.id if graph is not None else None
                return out.model_dump_json().encode()

        body = await run_in_threadpool(load)
        if len(cache) >= 512:
            cache.pop(next(iter(cache)))
        cache[policy_id] = body
    return Response(body, media_type="application/json")
