"""Lake jobs (area -> scenes -> water -> graph) and the graphs they store."""

import uuid
from pathlib import Path

from fastapi import APIRouter, HTTPException
from fastapi.responses import Response
from sqlalchemy.orm import Session

from server.api.checks import ERROR_RESPONSES, CheckedRoute
from server.api.deps import Planner, QueueDep, RowId, SessionDep, SettingsDep, Viewer, unprocessable
from server.api.files import overlay_png
from server.api.jobs import enqueued
from server.api.limits import check_source
from server.api.schemas import GraphOut, JobOut, LakeJobIn
from server.db.models import ImageryRun, LakeGraphRecord
from server.imagery.grid import Grid
from server.jobs.params import LakeParams
from shared.errors import VoyageurError

__all__ = ["router"]

router = APIRouter(prefix="/v1", route_class=CheckedRoute, responses=ERROR_RESPONSES)


@router.post("/lake-jobs", status_code=202, response_model=JobOut)
def create_lake_job(
    body: LakeJobIn, session: SessionDep, q: QueueDep, settings: SettingsDep, _: Planner
) -> JobOut:
    if (body.bbox is None) == (body.area is None):
        raise unprocessable("bbox", "give the area as bbox or as area (a GeoJSON polygon)")
    try:
        Grid.for_area(list(body.bbox) if body.bbox else body.area)
    except VoyageurError as exc:
        raise unprocessable("area" if body.area else "bbox", str(exc)) from None
    check_source(body, settings)
    params = LakeParams(
        **body.model_dump(mode="json", exclude={"bbox", "area"}),
        area=list(body.bbox) if body.bbox else body.area,
        folder=settings.resolved_data_dir / "areas" / "lake-jobs" / uuid.uuid4().hex,
    )
    return enqueued(session, q.enqueue(params, session=session))


def _graph(session: Session, graph_id: int) -> LakeGraphRecord:
    record = session.get(LakeGraphRecord, graph_id)
    if record is None:
        raise HTTPException(404, f"graph {graph_id} does not exist")
    return record


@router.get("/graphs/{graph_id}", response_model=GraphOut)
def get_graph(graph_id: RowId, session: SessionDep, _: Viewer) -> GraphOut:
    return GraphOut.model_validate(_graph(session, graph_id), from_attributes=True)


@router.get("/graphs/{graph_id}/water.png", response_class=Response)
def get_graph_water(graph_id: RowId, session: SessionDep, _: Viewer) -> Response:
    """The water-probability overlay (Web Mercator); its WGS84 bounds are the graph's `bounds`."""
    record = _graph(session, graph_id)
    run = session.get(ImageryRun, record.imagery_run_id) if record.imagery_run_id else None
    return overlay_png(Path(run.folder if run else record.folder), "water", f"graph {graph_id}")
