"""Areas (named lakes), their imagery runs and map overlays, and missions planned on them:
the HTTP routes."""

import uuid
from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import FileResponse, Response
from shapely.geometry import Point
from sqlalchemy.orm import Session

from server.api.checks import ERROR_RESPONSES, CheckedRoute
from server.api.deps import (
    Planner,
    QueueDep,
    RowId,
    SessionDep,
    SettingsDep,
    Viewer,
    bbox_query,
    unprocessable,
)
from server.api.files import overlay_png
from server.api.jobs import enqueued
from server.api.limits import at_most, check_source
from server.api.schemas import ImageryQueryIn, JobOut
from server.areas import service
from server.areas.schemas import (
    AreaIn,
    AreaOut,
    ImageryRunOut,
    MissionIn,
    MissionOut,
    MissionPlanIn,
    MissionPlanOut,
    SiteOut,
    SitesOut,
    SnapIn,
)
from server.db.models import Area, ImageryRun, Mission
from server.graph.build import snap_points
from server.imagery.grid import Grid, aoi_geometry
from server.imagery.rasters import read_probability
from server.jobs.params import ImageryParams, MissionParams
from server.settings import Settings
from server.water.quality import INDICES, suggest_sites
from shared.errors import VoyageurError
from shared.planning.problem import MAX_TARGETS

__all__ = ["router"]

router = APIRouter(prefix="/v1", route_class=CheckedRoute, responses=ERROR_RESPONSES)

LAYERS = ("water", "truecolour", "turbidity", "chlorophyll")


# Areas


def _area_out(area: Area) -> AreaOut:
    return AreaOut(
        id=area.id,
        name=area.name,
        description=area.description,
        geometry=area.geometry,
        bbox=[area.west, area.south, area.east, area.north],
        created_at=area.created_at,
    )


def _area(session: Session, area_id: int) -> Area:
    return service.found(session, Area, area_id, "area")


@router.post("/areas", status_code=201, response_model=AreaOut)
def create_area(body: AreaIn, session: SessionDep, _: Planner) -> AreaOut:
    if (body.bbox is None) == (body.geometry is None):
        raise unprocessable("bbox", "give the area as bbox or as geometry (a GeoJSON polygon)")
    field = "bbox" if body.bbox is not None else "geometry"
    outline = list(body.bbox) if body.bbox is not None else body.geometry
    try:
        geom = aoi_geometry(outline)
        if geom.geom_type not in {"Polygon", "MultiPolygon"}:
            raise unprocessable(field, f"a {geom.geom_type} is not an area; give a polygon")
        if not geom.is_valid:
            raise unprocessable(field, "the polygon crosses itself; draw it again")
        Grid.for_area(geom)  # the size limit
    except VoyageurError as exc:
        raise unprocessable(field, str(exc)) from None
    return _area_out(service.add_area(session, body.name, body.description, geom))


@router.get("/areas", response_model=list[AreaOut])
def list_areas(
    session: SessionDep,
    _: Viewer,
    q: Annotated[str | None, Query(max_length=200, description="part of the name")] = None,
    bbox: Annotated[
        str | None, Query(description="west,south,east,north: areas that overlap it")
    ] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
) -> list[AreaOut]:
    return [_area_out(a) for a in service.find_areas(session, q, bbox_query(bbox), limit)]


@router.get("/areas/{area_id}", response_model=AreaOut)
def get_area(area_id: RowId, session: SessionDep, _: Viewer) -> AreaOut:
    return _area_out(_area(session, area_id))


@router.delete("/areas/{area_id}", status_code=204)
def delete_area(area_id: RowId, session: SessionDep, _: Planner) -> Response:
    service.delete_area(session, area_id)
    return Response(status_code=204)


# Imagery runs


def _run_out(run: ImageryRun, request: Request) -> ImageryRunOut:
    overlays = {
        layer: {
            "url": str(request.url_for("get_imagery_overlay", run_id=run.id, layer=layer)),
            "bounds": entry["bounds"],
            "title": entry.get("title", layer),
        }
        for layer, entry in run.overlays.items()
    }
    return ImageryRunOut(
        id=run.id,
        area_id=run.area_id,
        job_id=run.job_id,
        query=run.query,
        overlays=overlays,
        summary=run.summary,
        created_at=run.created_at,
    )


def _run(session: Session, run_id: int) -> ImageryRun:
    return service.found(session, ImageryRun, run_id, "imagery run")


@router.post("/areas/{area_id}/imagery-jobs", status_code=202, response_model=JobOut)
def create_imagery_job(
    area_id: RowId,
    body: ImageryQueryIn,
    session: SessionDep,
    q: QueueDep,
    settings: SettingsDep,
    _: Planner,
) -> JobOut:
    """Fetch the area's scenes and make its water probability and overlays (a job)."""
    area = _area(session, area_id)
    check_source(body, settings)
    folder = settings.resolved_data_dir / "areas" / f"area-{area.id}" / uuid.uuid4().hex
    params = ImageryParams(**body.model_dump(), area_id=area.id, area=area.geometry, folder=folder)
    return enqueued(session, q.enqueue(params, session=session))


@router.get("/areas/{area_id}/imagery-runs", response_model=list[ImageryRunOut])
def list_imagery_runs(
    area_id: RowId, request: Request, session: SessionDep, _: Viewer
) -> list[ImageryRunOut]:
    return [_run_out(r, request) for r in service.imagery_runs(session, area_id)]


@router.get("/imagery-runs/{run_id}", response_model=ImageryRunOut)
def get_imagery_run(
    run_id: RowId, request: Request, session: SessionDep, _: Viewer
) -> ImageryRunOut:
    return _run_out(_run(session, run_id), request)


@router.get("/imagery-runs/{run_id}/{layer}.png", response_class=Response)
def get_imagery_overlay(run_id: RowId, layer: str, session: SessionDep, _: Viewer) -> Response:
    """A map overlay in Web Mercator: `water` (probability), `truecolour`, or a water-quality
    index (`turbidity`, `chlorophyll`) where the scenes allowed it."""
    if layer not in LAYERS:
        raise HTTPException(404, f"no layer {layer!r}; layers are {', '.join(LAYERS)}")
    return overlay_png(Path(_run(session, run_id).folder), layer, f"imagery run {run_id}")


@router.get("/imagery-runs/{run_id}/water_probability.tif", response_class=Response)
def get_imagery_raster(run_id: RowId, session: SessionDep, _: Viewer) -> Response:
    """The water-probability GeoTIFF (band 1 probability, band 2 valid observations)."""
    path = Path(_run(session, run_id).folder) / "water_probability.tif"
    if not path.exists():
        raise HTTPException(404, f"imagery run {run_id} has no raster on this server")
    return FileResponse(
        path, media_type="image/tiff", filename=f"water_probability_run_{run_id}.tif"
    )


@router.post("/imagery-runs/{run_id}/snap")
def snap(run_id: RowId, body: SnapIn, session: SessionDep, _: Planner) -> list[dict[str, Any]]:
    """Where points land on sure water (what the graph build will do), with a warning each.

    Planner-level: it reads a raster per call, which is work anonymous readers may not ask of
    the server."""
    folder = Path(_run(session, run_id).folder)
    try:
        probability, grid = read_probability(folder / "water_probability.tif")
        return snap_points(probability, grid, list(body.points), body.graph)
    except VoyageurError as exc:
        raise unprocessable("graph", str(exc)) from None


@router.get("/imagery-runs/{run_id}/sites", response_model=SitesOut)
def suggest_sampling_sites(
    run_id: RowId,
    session: SessionDep,
    _: Planner,
    count: Annotated[int, Query(ge=1, le=MAX_TARGETS, description="how many sites")] = 5,
    index: Annotated[
        Literal["ndti", "ndci"], Query(description="ndti: turbidity; ndci: chlorophyll-a")
    ] = "ndti",
) -> SitesOut:
    """Sampling sites the imagery suggests: spread over the lake's sure water and over a
    water-quality index's seasonal median (k-means in place and index), most extreme first.

    Planner-level, like snap: each call clusters the run's water pixels (about a second)."""
    folder = Path(_run(session, run_id).folder)
    try:
        sites, spread = suggest_sites(folder, count, index)
    except LookupError as exc:
        raise unprocessable("index", str(exc)) from None
    except ValueError as exc:
        raise unprocessable("count", str(exc)) from None
    return SitesOut(
        index=index,
        title=INDICES[index],
        percentiles=spread,
        sites=[SiteOut(**s.as_dict()) for s in sites],
    )


# Missions


def _mission_out(m: Mission) -> MissionOut:
    return MissionOut(
        id=m.id,
        area_id=m.area_id,
        name=m.name,
        start=m.start,
        targets=m.targets,
        graph=m.graph_options,
        solver=m.solver_options,
        created_at=m.created_at,
        updated_at=m.updated_at,
    )


def _mission(session: Session, mission_id: int) -> Mission:
    return service.found(session, Mission, mission_id, "mission")


def _check_mission(body: MissionIn, session: Session, settings: Settings) -> Area:
    area = session.get(Area, body.area_id)
    if area is None:
        raise unprocessable("area_id", f"area {body.area_id} does not exist")
    if len(body.targets) > settings.max_targets:
        raise unprocessable(
            "targets", f"{len(body.targets)} targets; the limit is {settings.max_targets}"
        )
    at_most(body.solver.time_limit_s, settings, "max_job_seconds", "solver.time_limit_s")
    outline = aoi_geometry(area.geometry)
    named = [("start", body.start)] + [(f"target {i + 1}", t) for i, t in enumerate(body.targets)]
    for name, (lon, lat) in named:
        if not outline.covers(Point(lon, lat)):
            raise unprocessable(
                "start" if name == "start" else "targets",
                f"{name} ({lon:.6f}, {lat:.6f}) lies outside area {area.name!r}; move it "
                "inside or grow the area",
            )
    seen: dict[tuple[float, float], str] = {}
    for name, point in named:
        key = (round(point[0], 7), round(point[1], 7))
        if key in seen:
            raise unprocessable("targets", f"{name} is at the same place as {seen[key]}")
        seen[key] = name
    return area


def _apply(mission: Mission, body: MissionIn) -> None:
    mission.area_id = body.area_id
    mission.name = body.name
    mission.start = list(body.start)
    mission.targets = [list(t) for t in body.targets]
    mission.graph_options = body.graph.model_dump(exclude_defaults=True)
    mission.solver_options = body.solver.model_dump(exclude_none=True)


@router.post("/missions", status_code=201, response_model=MissionOut)
def create_mission(
    body: MissionIn, session: SessionDep, settings: SettingsDep, _: Planner
) -> MissionOut:
    _check_mission(body, session, settings)
    mission = Mission()
    _apply(mission, body)
    session.add(mission)
    session.flush()
    return _mission_out(mission)


@router.put("/missions/{mission_id}", response_model=MissionOut)
def replace_mission(
    mission_id: RowId, body: MissionIn, session: SessionDep, settings: SettingsDep, _: Planner
) -> MissionOut:
    """Move the start or targets, change options; plans made before keep what they used."""
    mission = _mission(session, mission_id)
    _check_mission(body, session, settings)
    _apply(mission, body)
    session.flush()
    return _mission_out(mission)


@router.get("/missions", response_model=list[MissionOut])
def list_missions(
    session: SessionDep,
    _: Viewer,
    area_id: Annotated[int | None, Query(ge=1, le=2**63 - 1)] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
) -> list[MissionOut]:
    return [_mission_out(m) for m in service.missions(session, area_id, limit)]


@router.get("/missions/{mission_id}", response_model=MissionOut)
def get_mission(mission_id: RowId, session: SessionDep, _: Viewer) -> MissionOut:
    return _mission_out(_mission(session, mission_id))


@router.post("/missions/{mission_id}/plan-jobs", status_code=202, response_model=JobOut)
def create_mission_plan_job(
    mission_id: RowId,
    body: MissionPlanIn,
    session: SessionDep,
    q: QueueDep,
    settings: SettingsDep,
    _: Planner,
) -> JobOut:
    """Build the mission's lake graph on an imagery run and solve it (one job)."""
    mission = _mission(session, mission_id)
    if body.imagery_run_id is not None:
        run = session.get(ImageryRun, body.imagery_run_id)
        if run is None or run.area_id != mission.area_id:
            raise unprocessable(
                "imagery_run_id",
                f"imagery run {body.imagery_run_id} is not a run of area {mission.area_id}",
            )
    else:
        run = service.newest_run(session, mission.area_id)
        if run is None:
            raise unprocessable(
                "imagery_run_id",
                f"area {mission.area_id} has no imagery yet; start an imagery job for it first",
            )
    at_most(body.time_limit_s, settings, "max_job_seconds", "time_limit_s")
    params = MissionParams(
        mission_id=mission.id,
        imagery_run_id=run.id,
        prior_strength=settings.prior_strength if body.learn else None,
        passage_match_m=settings.passage_match_m,
    )
    job_id = q.enqueue(params, time_limit_s=body.time_limit_s, session=session)
    return enqueued(session, job_id)


@router.get("/missions/{mission_id}/plans", response_model=list[MissionPlanOut])
def list_mission_plans(mission_id: RowId, session: SessionDep, _: Viewer) -> list[MissionPlanOut]:
    """Every graph built for the mission, newest first, with the policy solved on it."""
    return [
        MissionPlanOut(
            graph_id=graph.id,
            instance_id=graph.instance_id,
            imagery_run_id=graph.imagery_run_id,
            job_id=graph.job_id,
            policy_id=policy.id if policy else None,
            status=policy.status if policy else None,
            expected_cost=policy.expected_cost if policy else None,
            lower_bound=policy.lower_bound if policy else None,
            created_at=graph.created_at,
        )
        for graph, policy in service.mission_plans(session, mission_id)
    ]
