"""Water masks on a real coastal scene and on synthetic corner cases."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rasterio

from server.errors import RasterError
from server.water import iou, mndwi, ndwi, scene_water, water_mask, water_probability

ABERYSTWYTH = (
    Path(__file__).parents[2] / "fixtures" / "sentinel2" / "aberystwyth_20210527_s2_subset.tif"
)


@pytest.fixture(scope="module")
def bands():
    with rasterio.open(ABERYSTWYTH) as src:
        return src.read()  # B2, B3, B4, B5, B6, B7, B8, B8A, B11, B12


@pytest.fixture(scope="module")
def coast(bands):
    return ndwi(bands[1], bands[6])  # green B03, NIR B08


def test_real_coast_sea_is_water_and_town_is_not(coast):
    mask = water_mask(coast)
    assert mask.method == "mixture"
    # Open sea along the western edge; fields and town inland to the east.
    assert mask.water[20:80, 2:20].mean() > 0.99
    assert mask.water[250:330, 150:320].mean() < 0.01
    assert mask.water[100:200, 150:300].mean() < 0.02  # the town, NDWI close to 0
    assert 0.08 < mask.water.mean() < 0.2


def test_swir_adds_the_coastal_water_ndwi_misses_but_not_the_town(bands, coast):
    # The finding: NDWI's mixture misses ~2,300 px of coastal and turbid water.
    by_ndwi = water_mask(coast)
    by_mndwi = water_mask(mndwi(bands[1], bands[8]))  # SWIR B11
    joint = scene_water(bands[1], bands[6], swir=bands[8])
    assert joint.method == "joint" and joint.mndwi_threshold == pytest.approx(by_mndwi.threshold)
    assert not (by_ndwi.water & ~joint.water).any()  # everything NDWI saw stays water
    shore = np.s_[200:280, 15:45]  # the beach south of the harbour, surf and wet sand
    assert joint.water[shore].sum() > by_ndwi.water[shore].sum() + 300
    # MNDWI alone also takes a few hundred roofs and roads inland for water; the contact
    # rule leaves out every region that does not touch NDWI's water.
    inland = np.s_[100:330, 120:320]
    assert by_mndwi.water[inland].sum() > 100
    assert joint.water[inland].sum() <= by_ndwi.water[inland].sum() + 10
    assert 14_000 < joint.water.sum() < 15_500
    assert 0.9 < iou(joint.water, coast > 0) < 0.95


def test_without_swir_the_mask_is_ndwis_mixture(bands, coast):
    plain = scene_water(bands[1], bands[6])
    assert plain.method == "mixture" and plain.mndwi_threshold is None
    assert np.array_equal(plain.water, water_mask(coast).water)


def test_a_channel_too_narrow_for_20_m_swir_stays_water():
    # A 1 px channel at 10 m is nearly invisible in a 20 m SWIR band: NDWI keeps it.
    rng = np.random.default_rng(4)
    water = np.zeros((120, 120), bool)
    water[:, :40] = True
    water[60, 40:] = True  # the channel
    green = np.where(water, 0.07, 0.09) + rng.normal(0, 0.004, water.shape)
    nir = np.where(water, 0.02, 0.28) + rng.normal(0, 0.01, water.shape)
    swir20 = np.where(water, 0.01, 0.2).reshape(60, 2, 60, 2).mean(axis=(1, 3))
    swir = np.repeat(np.repeat(swir20, 2, axis=0), 2, axis=1)
    joint = scene_water(green, nir, swir=swir)
    assert joint.water[60, 40:].all()
    assert iou(joint.water, water) > 0.97


def test_iou_counts_only_where_asked():
    a = np.array([[True, True], [False, False]])
    b = np.array([[True, False], [False, True]])
    assert iou(a, b) == pytest.approx(1 / 3)
    assert iou(a, b, np.array([[True, False], [True, False]])) == 1.0
    assert iou(np.zeros((2, 2), bool), np.zeros((2, 2), bool)) == 1.0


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
