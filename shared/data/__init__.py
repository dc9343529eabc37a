"""Reference data bundled with Voyageur (see README.md in this folder for sources)."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import Any

__all__ = ["NATURAL_EARTH_LAKES", "natural_earth_lakes"]

NATURAL_EARTH_LAKES = Path(__file__).with_name("natural_earth_lakes_north_america.geojson")


@cache
def natural_earth_lakes() -> dict[str, Any]:
    """Natural Earth's North American lake outlines (public domain), as a FeatureCollection."""
    document: dict[str, Any] = json.loads(NATURAL_EARTH_LAKES.read_text(encoding="utf-8"))
    return document
