"""Water probability from Sentinel-2: NDWI, a per-scene two-component mixture, time average."""

from server.water.probability import (
    WaterMask,
    ndwi,
    water_mask,
    water_probability,
)

__all__ = ["WaterMask", "ndwi", "water_mask", "water_probability"]
