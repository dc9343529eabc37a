"""Water probability from Sentinel-2: NDWI and MNDWI, per-scene mixtures, time average."""

from server.water.probability import (
    WaterMask,
    iou,
    mndwi,
    ndwi,
    scene_water,
    water_mask,
    water_probability,
)

__all__ = [
    "WaterMask",
    "iou",
    "mndwi",
    "ndwi",
    "scene_water",
    "water_mask",
    "water_probability",
]
