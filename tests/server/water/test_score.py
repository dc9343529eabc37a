"""`voyageur bench water`: every mask of a real scene scored against references a user holds."""

from __future__ import annotations

import json

import numpy as np
import pytest
import rasterio
from rasterio.warp import transform_bounds

from server.errors import RasterError
from server.water import ndwi, water_mask
from server.water.score import score_scene
from tests.fixtures.cli import voyageur
from tests.server.water.test_probability import ABERYSTWYTH

BANDS = {"green_band": 2, "nir_band": 7, "swir_band": 9}


@pytest.fixture(scope="module")
def classes(tmp_path_factory):
    """A land-cover reference on the scene's grid: class 3 where NDWI's mixture saw
    water, class 1 elsewhere."""
    with rasterio.open(ABERYSTWYTH) as src:
        bands = src.read()
        profile = src.profile
    cover = np.where(water_mask(ndwi(bands[1], bands[6])).water, 3, 1).astype(np.uint8)
    path = tmp_path_factory.mktemp("reference") / "cover.tif"
    profile |= {"count": 1, "dtype": "uint8", "nodata": 0}
    with rasterio.open(path, "w", **profile) as dst:
        dst.write(cover, 1)
    return path


def test_each_mask_is_scored_against_each_reference(classes):
    scores = score_scene(ABERYSTWYTH, **BANDS, reference=classes, reference_water=3)
    names = [s.name for s in scores.scores]
    assert names == [
        "NDWI > 0",
        "NDWI mixture",
        "MNDWI > 0",
        "MNDWI mixture",
        "joint (NDWI and MNDWI)",
    ]
    assert list(scores.references) == ["NDWI > 0", "reference"]
    by_name = {s.name: s for s in scores.scores}
    # The reference is the NDWI mixture itself: a perfect score, nothing missed or invented.
    mixture = by_name["NDWI mixture"]
    assert mixture.iou["reference"] == 1.0
    assert mixture.missed_px["reference"] == mixture.false_px["reference"] == 0
    joint = by_name["joint (NDWI and MNDWI)"]
    assert joint.missed_px["reference"] == 0  # the joint mask keeps all of NDWI's water
    assert joint.false_px["reference"] == joint.water_px - mixture.water_px
    assert by_name["NDWI > 0"].iou["NDWI > 0"] == 1.0


def test_a_geojson_reference_and_the_command(tmp_path):
    # The western 40 % of the scene as one water polygon, in WGS84.
    with rasterio.open(ABERYSTWYTH) as src:
        west, south, east, north = transform_bounds(src.crs, "EPSG:4326", *src.bounds)
    edge = west + 0.4 * (east - west)
    ring = [[west, south], [edge, south], [edge, north], [west, north], [west, south]]
    polygon = {"type": "Polygon", "coordinates": [ring]}
    reference = tmp_path / "sea.geojson"
    reference.write_text(json.dumps({"type": "Feature", "geometry": polygon}), encoding="utf-8")
    run = voyageur(
        "bench",
        "water",
        str(ABERYSTWYTH),
        "--green-band",
        "2",
        "--nir-band",
        "7",
        "--reference",
        str(reference),
        "--out-dir",
        str(tmp_path / "out"),
    )
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    assert summary["references"]["reference"] == pytest.approx(0.4 * summary["valid_px"], 0.05)
    assert [m["name"] for m in summary["masks"]] == ["NDWI > 0", "NDWI mixture"]
    assert "vs reference" in run.stderr  # the table a person reads
    assert (tmp_path / "out" / "scores.json").exists()
    with open(tmp_path / "out" / "water_masks.png", "rb") as picture:
        assert picture.read(8) == b"\x89PNG\r\n\x1a\n"


def test_a_reference_without_the_water_class_is_named(classes):
    with pytest.raises(RasterError, match="no pixel of value 6 over the scene; check"):
        score_scene(ABERYSTWYTH, **BANDS, reference=classes, reference_water=6)
    with pytest.raises(RasterError, match="does not exist"):
        score_scene(ABERYSTWYTH, **BANDS, reference=classes.with_name("missing.tif"))
