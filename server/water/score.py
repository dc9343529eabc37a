"""How good a water mask is: every mask the project can make from a scene, scored by water IoU
against NDWI > 0, SCL's water class and a reference the user holds.

`voyageur bench water` runs this. A reference is a raster (any grid and CRS: it is warped
onto the scene's, nearest neighbour) or a GeoJSON of water polygons; no reference ships with
the project, so whoever holds one measures the target with it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from rasterio.enums import Resampling
from rasterio.errors import RasterioIOError

from server.errors import RasterError
from server.imagery.grid import Grid
from server.imagery.rasters import read_bands, read_onto
from server.imagery.scenes import SCL_WATER
from server.water.probability import iou, mndwi, ndwi, scene_water, water_mask

__all__ = ["MaskScore", "WaterScores", "plot_scores", "read_reference", "score_scene"]

BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class MaskScore:
    """One mask against each reference: water IoU, and pixels missed and invented."""

    name: str
    water_px: int
    iou: dict[str, float]
    missed_px: dict[str, int]
    false_px: dict[str, int]


@dataclass
class WaterScores:
    """Every mask of one scene, scored; `masks` keeps the arrays for the picture."""

    scene: str
    valid_px: int
    references: dict[str, int]
    """Each reference's name and its water pixels."""
    scores: list[MaskScore]
    masks: dict[str, BoolArray] = field(repr=False, default_factory=dict)
    reference_masks: dict[str, BoolArray] = field(repr=False, default_factory=dict)
    grid: Grid | None = field(repr=False, default=None)

    def summary(self) -> dict[str, Any]:
        return {
            "scene": self.scene,
            "valid_px": self.valid_px,
            "references": self.references,
            "masks": [s.__dict__ for s in self.scores],
        }


def read_reference(path: str | Path, grid: Grid, water_value: int | None = None) -> BoolArray:
    """A reference's water on `grid`: a raster's pixels equal to `water_value` (any non-zero
    value when it is None), or the inside of a GeoJSON's polygons."""
    path = Path(path)
    if not path.exists():
        raise RasterError(f"reference {path} does not exist")
    if path.suffix.lower() in {".geojson", ".json"}:
        return _rasterise(path, grid)
    try:
        values = read_onto(path, grid, Resampling.nearest)
    except RasterioIOError as exc:
        raise RasterError(f"cannot read the reference {path} as a raster ({exc})") from None
    water: BoolArray = values == water_value if water_value is not None else values > 0
    if not water.any():
        what = f"value {water_value}" if water_value is not None else "a non-zero value"
        raise RasterError(
            f"reference {path} has no pixel of {what} over the scene; check "
            "--reference-water (the class number of water) and that it covers the scene"
        )
    return water


def _rasterise(path: Path, grid: Grid) -> BoolArray:
    from rasterio.features import rasterize
    from rasterio.warp import transform_geom

    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise RasterError(f"cannot read the reference {path} as GeoJSON ({exc})") from None
    features = data.get("features", [data]) if isinstance(data, dict) else []
    shapes = [
        transform_geom("EPSG:4326", grid.crs, f.get("geometry", f))
        for f in features
        if isinstance(f, dict) and (f.get("geometry") or f.get("coordinates"))
    ]
    if not shapes:
        raise RasterError(f"reference {path} holds no geometry; give water polygons in WGS84")
    burnt = rasterize(
        [(s, 1) for s in shapes],
        out_shape=(grid.height, grid.width),
        transform=grid.transform,
        fill=0,
        dtype="uint8",
    )
    water: BoolArray = burnt > 0
    return water


def score_scene(
    path: str | Path,
    green_band: int,
    nir_band: int,
    *,
    swir_band: int | None = None,
    scl_band: int | None = None,
    reference: str | Path | None = None,
    reference_water: int | None = None,
) -> WaterScores:
    """Make each mask the scene allows and score it against each reference there is."""
    wanted = {"green": green_band, "nir": nir_band}
    if swir_band is not None:
        wanted["swir"] = swir_band
    bands, valid, grid = read_bands(path, wanted)
    scl = None
    if scl_band is not None:
        # SCL's no-data (0) is a class, not a reflectance: read it apart from `valid`.
        scl_bands, _, _ = read_bands(path, {"scl": scl_band})
        scl = scl_bands["scl"]
    green, nir = bands["green"], bands["nir"]
    index = ndwi(green, nir)
    masks: dict[str, BoolArray] = {
        "NDWI > 0": valid & (index > 0),
        "NDWI mixture": water_mask(index, valid).water,
    }
    if "swir" in bands:
        modified = mndwi(green, bands["swir"])
        masks["MNDWI > 0"] = valid & (modified > 0)
        masks["MNDWI mixture"] = water_mask(modified, valid).water
        masks["joint (NDWI and MNDWI)"] = scene_water(green, nir, valid, swir=bands["swir"]).water
    references: dict[str, BoolArray] = {"NDWI > 0": masks["NDWI > 0"]}
    if scl is not None:
        references["SCL water"] = scl == SCL_WATER
    if reference is not None:
        references["reference"] = read_reference(reference, grid, reference_water)
    scores = [
        MaskScore(
            name=name,
            water_px=int(np.count_nonzero(mask)),
            iou={r: round(iou(mask, truth, valid), 4) for r, truth in references.items()},
            missed_px={
                r: int(np.count_nonzero(truth & ~mask & valid)) for r, truth in references.items()
            },
            false_px={
                r: int(np.count_nonzero(mask & ~truth & valid)) for r, truth in references.items()
            },
        )
        for name, mask in masks.items()
    ]
    return WaterScores(
        scene=str(path),
        valid_px=int(np.count_nonzero(valid)),
        references={r: int(np.count_nonzero(m & valid)) for r, m in references.items()},
        scores=scores,
        masks=masks,
        reference_masks=references,
        grid=grid,
    )


def plot_scores(scores: WaterScores, out: Path) -> Path:
    """Each mask against the strongest reference (the user's, else SCL's, else NDWI > 0):
    agreed water, missed water, invented water; km axes and a scale bar."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    from server.graph.figure import scale_bar

    name = next(r for r in ("reference", "SCL water", "NDWI > 0") if r in scores.references)
    truth = scores.reference_masks[name]
    panels = [s for s in scores.scores if s.name != name]
    columns = min(3, len(panels))
    rows = -(-len(panels) // columns)
    fig, axes = plt.subplots(
        rows, columns, figsize=(4.6 * columns, 4.4 * rows + 0.6), dpi=100, squeeze=False
    )
    colours = ListedColormap(["#f2efe6", "#2b6cb0", "#e8a317", "#d33a2c"])
    assert scores.grid is not None
    k = scores.grid.resolution_m / 1000
    height, width = truth.shape
    extent = (0.0, width * k, 0.0, height * k)
    for ax, score in zip(axes.ravel(), panels, strict=False):
        mask = scores.masks[score.name]
        classes = np.where(truth & mask, 1, np.where(truth, 2, np.where(mask, 3, 0)))
        ax.imshow(classes, cmap=colours, vmin=0, vmax=3, extent=extent, interpolation="nearest")
        ax.set_title(f"{score.name}\nIoU {score.iou[name]:.3f} against {name}", fontsize=10)
        ax.set_xlabel("km east")
        ax.set_ylabel("km north")
        scale_bar(ax, extent[1])
    for ax in axes.ravel()[len(panels) :]:
        ax.axis("off")
    fig.legend(
        handles=[
            Patch(color="#2b6cb0", label="water in both"),
            Patch(color="#e8a317", label=f"water in {name} only (missed)"),
            Patch(color="#d33a2c", label="water in the mask only (invented)"),
            Patch(color="#f2efe6", label="land in both"),
        ],
        loc="lower center",
        ncol=4,
        frameon=False,
    )
    fig.suptitle(f"Water masks of {Path(scores.scene).name}, {scores.grid.resolution_m:g} m pixels")
    fig.tight_layout(rect=(0, 0.05, 1, 0.97))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
