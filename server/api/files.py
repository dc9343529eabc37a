"""Files a job wrote, served to browsers: a run's map overlays."""

from __future__ import annotations

from pathlib import Path

from fastapi import HTTPException
from fastapi.responses import FileResponse, Response

from server.imagery.overlay import read_overlays

__all__ = ["overlay_png"]


def overlay_png(folder: Path, layer: str, what: str) -> Response:
    """A layer's PNG from a run's folder, or 404 naming what has none."""
    entry = read_overlays(folder).get(layer)
    if entry is None or not (folder / entry["file"]).exists():
        raise HTTPException(404, f"{what} has no {layer} overlay on this server")
    # Immutable once written: let browsers and the field laptop keep it.
    return FileResponse(
        folder / entry["file"],
        media_type="image/png",
        headers={"Cache-Control": "private, max-age=86400, immutable"},
    )
