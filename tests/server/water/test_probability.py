"""Water masks on a real coastal scene and on synthetic corner cases."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rasterio

from server.errors import RasterError
from server.water import ndwi, water_mask, water_probability

ABERYSTWYTH = (
    Path(__file__).parents[2] / "fixtures" / "sentinel2" / "aberystwyth_20210527_s2_subset.tif"
)


@pytest.fixture(scope="module")
def coast():
    with rasterio.open(ABERYSTWYTH) as src:
        bands = src.read()
    return ndwi(bands[1], bands[6])  # green B03, NIR B08


def test_real_coast_sea_is_water_and_town_is_not(coast):
    mask = water_mask(coast)
    assert mask.method == "mixture"
    # Open sea along the western edge; fields and town inland to the east.
    assert mask.water[20:80, 2:20].mean() > 0.99
    assert mask.water[250:330, 150:320].mean() < 0.01
    assert mask.water[100:200, 150:300].mean() < 0.02  # the town, NDWI close to 0
    assert 0.08 < mask.water.mean() < 0.2


def test_small_water_fraction_is_still_found():
    rng = np.random.default_rng(1)
    index = rng.normal(-0.5, 0.08, (300, 300)).astype(np.float32)
    index[10:25, 10:25] = rng.normal(0.4, 0.05, (15, 15))  # 0.25 % of the scene
    mask = water_mask(index)
    assert mask.water[10:25, 10:25].mean() > 0.95
    assert mask.water.sum() < 300


def test_unimodal_scene_falls_back_to_zero_threshold():
    rng = np.random.default_rng(2)
    land = rng.normal(-0.5, 0.05, (200, 200)).astype(np.float32)
    mask = water_mask(land)
    assert mask.method == "fallback" and mask.threshold == 0.0
    assert not mask.water.any()
    lake = rng.normal(0.5, 0.05, (200, 200)).astype(np.float32)
    assert water_mask(lake).water.mean() > 0.99


def test_clouds_are_left_out_of_the_average():
    wet = np.full((4, 4), 0.5, np.float32)
    dry = np.full((4, 4), -0.5, np.float32)
    clear = np.ones((4, 4), bool)
    cloudy = clear.copy()
    cloudy[0, 0] = False
    masks = [water_mask(wet, clear), water_mask(dry, cloudy), water_mask(wet, clear)]
    prob, count = water_probability(masks)
    assert prob[0, 0] == pytest.approx(1.0) and count[0, 0] == 2
    assert prob[1, 1] == pytest.approx(2 / 3) and count[1, 1] == 3
    never = water_mask(wet, ~clear | np.eye(4, dtype=bool))
    prob, count = water_probability([never])
    assert np.isnan(prob[0, 1]) and count[0, 1] == 0


def test_no_valid_pixels_is_a_clear_error():
    with pytest.raises(RasterError, match="no valid pixels"):
        water_mask(np.zeros((3, 3), np.float32), np.zeros((3, 3), bool))
