"""The web map's offline base: bundled lake outlines (Natural Earth) for any view's bounding box.

Field laptops are often offline, so the map cannot count on online tiles. The outlines are
indexed once per process; a view gets the lakes that meet it, simplified to what its size can
show.
"""

from __future__ import annotations

from functools import cache
from typing import Any

from shapely import STRtree, box, simplify
from shapely.geometry import mapping, shape
from shapely.geometry.base import BaseGeometry

from shared.data import natural_earth_lakes

__all__ = ["ATTRIBUTION", "lakes_in"]

ATTRIBUTION = "Lakes: Natural Earth (public domain)"


@cache
def _index() -> tuple[STRtree, list[BaseGeometry], list[str]]:
    features = natural_earth_lakes()["features"]
    shapes = [shape(f["geometry"]) for f in features]
    names = [str(f["properties"].get("name") or "") for f in features]
    return STRtree(shapes), shapes, names


def lakes_in(bbox: tuple[float, float, float, float], limit: int = 400) -> dict[str, Any]:
    """The lakes that meet `bbox` (west, south, east, north), largest first, as GeoJSON."""
    tree, shapes, names = _index()
    view = box(*bbox)
    found = sorted(tree.query(view, predicate="intersects"), key=lambda i: -shapes[i].area)
    tolerance = max(bbox[2] - bbox[0], bbox[3] - bbox[1]) / 1500
    features = [
        {
            "type": "Feature",
            "geometry": mapping(simplify(shapes[i], tolerance, preserve_topology=True)),
            "properties": {"name": names[i]},
        }
        for i in found[:limit]
    ]
    return {"type": "FeatureCollection", "features": features, "attribution": ATTRIBUTION}
