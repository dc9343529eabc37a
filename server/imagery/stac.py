"""Finding Sentinel-2 L2A scenes: a STAC API (pystac-client) or a local static catalogue.

Both sources answer the same question (scenes over an area, in seasonal windows, under a cloud
cover) with `pystac.Item`s, so everything after the search is one code path.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pystac
from pystac_client import Client
from pystac_client.exceptions import APIError
from shapely.geometry import box, mapping

from server.errors import ImageryError
from server.imagery.grid import aoi_geometry
from server.settings import EARTH_SEARCH_URL

__all__ = [
    "EARTH_SEARCH_URL",
    "SENTINEL2_COLLECTION",
    "SceneQuery",
    "search_api",
    "search_catalog",
    "seasonal_windows",
]

SENTINEL2_COLLECTION = "sentinel-2-l2a"

Window = tuple[dt.datetime, dt.datetime]


def seasonal_windows(
    years: Iterable[int], month: int = 6, day: int = 1, days: int = 30
) -> list[Window]:
    """The same stretch of each year, e.g. 30 days from 1 June for 2018-2022."""
    windows = []
    for year in years:
        start = dt.datetime(year, month, day, tzinfo=dt.UTC)
        windows.append((start, start + dt.timedelta(days=days) - dt.timedelta(seconds=1)))
    if not windows:
        raise ImageryError("no years given: name at least one year to search")
    return windows


@dataclass(frozen=True)
class SceneQuery:
    """What to look for: an area (WGS84), seasonal windows, a cloud-cover ceiling."""

    aoi: Any
    windows: Sequence[Window]
    max_cloud_cover: float = 30.0
    collection: str = SENTINEL2_COLLECTION
    limit: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def geometry(self) -> Any:
        return aoi_geometry(self.aoi, need_area=False)

    def datetime_ranges(self) -> list[str]:
        return [
            f"{a.isoformat().replace('+00:00', 'Z')}/{b.isoformat().replace('+00:00', 'Z')}"
            for a, b in self.windows
        ]


def _dedupe(items: Iterable[pystac.Item]) -> list[pystac.Item]:
    seen: dict[str, pystac.Item] = {}
    for item in items:
        seen.setdefault(item.id, item)
    return sorted(seen.values(), key=lambda i: (i.datetime or dt.datetime.min, i.id))


def search_api(query: SceneQuery, url: str = EARTH_SEARCH_URL) -> list[pystac.Item]:
    """Search a STAC API for the query's scenes, one request series per seasonal window."""
    try:
        client = Client.open(url)
        found: list[pystac.Item] = []
        for window in query.datetime_ranges():
            search = client.search(
                collections=[query.collection],
                intersects=mapping(query.geometry),
                datetime=window,
                query={"eo:cloud_cover": {"lt": query.max_cloud_cover}},
                max_items=query.limit,
            )
            found.extend(search.items())
    except APIError as exc:
        # The answer's first line only: a long echo of someone else's server helps nobody.
        said = (str(exc).strip().splitlines() or [""])[0][:200]
        raise ImageryError(f"STAC API at {url} refused the search: {said}") from None
    except OSError as exc:  # connection errors from requests derive from OSError
        raise ImageryError(
            f"cannot reach the STAC API at {url} ({exc}); check the URL or "
            "use a local catalogue with --catalog"
        ) from None
    return _dedupe(found)


def _in_windows(when: dt.datetime | None, windows: Sequence[Window]) -> bool:
    if when is None:
        return False
    if when.tzinfo is None:
        when = when.replace(tzinfo=dt.UTC)
    return any(a <= when <= b for a, b in windows)


def search_catalog(query: SceneQuery, catalog: str | Path) -> list[pystac.Item]:
    """The same search over a static STAC catalogue on disk (its assets local GeoTIFFs)."""
    path = Path(catalog)
    if path.is_dir():
        path = path / "catalog.json"
    if not path.exists():
        raise ImageryError(f"{path}: no STAC catalogue here (expected a catalog.json)")
    root = pystac.Catalog.from_file(str(path))
    area = query.geometry
    found = []
    for item in root.get_items(recursive=True):
        if item.bbox is None or not box(*item.bbox).intersects(area):
            continue
        collection = item.collection_id
        if collection is not None and collection != query.collection:
            continue
        if not _in_windows(item.datetime, query.windows):
            continue
        cloud = item.properties.get("eo:cloud_cover")
        if cloud is not None and float(cloud) >= query.max_cloud_cover:
            continue
        found.append(item)
    items = _dedupe(found)
    return items if query.limit is None else items[: query.limit]
