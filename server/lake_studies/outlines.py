"""Lake outlines: a bundled set or a GeoJSON FeatureCollection, kept by the size of their box."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from importlib import resources
from typing import Any

from shapely.geometry import MultiPolygon, Polygon, mapping, shape
from shapely.geometry.base import BaseGeometry

from server.lake_studies.spec import BUNDLED_SETS, LakeStudySpec
from shared.errors import VoyageurError

__all__ = ["Lake", "OutlineError", "box_km", "select_lakes"]


class OutlineError(VoyageurError):
    """The lake outlines cannot be used: what is wrong and how to fix it."""


@dataclass(frozen=True)
class Lake:
    """One lake of a study: its place in the filtered set, its name and outline (WGS84)."""

    index: int
    name: str
    outline: BaseGeometry

    @property
    def geojson(self) -> dict[str, Any]:
        return dict(mapping(self.outline))


def box_km(geometry: BaseGeometry) -> tuple[float, float]:
    """Width and height of a WGS84 geometry's bounding box, km (spherical, at its mid-latitude:
    within 1 % for a 10 km lake)."""
    west, south, east, north = geometry.bounds
    mid = math.radians((south + north) / 2)
    return (east - west) * 111.32 * math.cos(mid), (north - south) * 110.57


def _collection(lakes: str | dict[str, Any]) -> dict[str, Any]:
    if isinstance(lakes, str):
        text = resources.files("shared.data").joinpath(BUNDLED_SETS[lakes]).read_text("utf-8")
        data: dict[str, Any] = json.loads(text)
        return data
    return lakes


def select_lakes(spec: LakeStudySpec) -> list[Lake]:
    """The outlines whose box sides are both within [min_km, max_km], in the set's order."""
    data = _collection(spec.lakes)
    if data.get("type") != "FeatureCollection" or not isinstance(data.get("features"), list):
        raise OutlineError(
            "lakes: expected a GeoJSON FeatureCollection of lake polygons (type "
            f"{data.get('type')!r}); export the outlines as GeoJSON"
        )
    lakes: list[Lake] = []
    for i, feature in enumerate(data["features"]):
        try:
            geometry = shape(feature["geometry"])
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise OutlineError(f"lakes: feature {i} has no readable geometry ({exc})") from None
        if not isinstance(geometry, Polygon | MultiPolygon):
            raise OutlineError(
                f"lakes: feature {i} is a {geometry.geom_type}, not a polygon; a lake study "
                "needs lake outlines"
            )
        if not geometry.is_valid:
            geometry = geometry.buffer(0)
        west, south, east, north = geometry.bounds
        if not (-180 <= west <= east <= 180 and -90 <= south <= north <= 90):
            raise OutlineError(
                f"lakes: feature {i} lies outside longitude/latitude ({geometry.bounds}); "
                "give the outlines in WGS84 (EPSG:4326)"
            )
        width, height = box_km(geometry)
        if spec.min_km <= width <= spec.max_km and spec.min_km <= height <= spec.max_km:
            properties = feature.get("properties") or {}
            name = str(properties.get("name") or f"lake {i}")
            lakes.append(Lake(len(lakes), name, geometry))
            if spec.max_lakes is not None and len(lakes) == spec.max_lakes:
                break
    if not lakes:
        raise OutlineError(
            f"lakes: none of the {len(data['features'])} outlines has a box of "
            f"{spec.min_km:g}-{spec.max_km:g} km a side; widen min_km/max_km"
        )
    return lakes
