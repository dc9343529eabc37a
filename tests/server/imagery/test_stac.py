"""STAC search against recorded Earth Search traffic (network blocked), grids, offsets."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import pystac
import pytest

from server.errors import ImageryError
from server.imagery.grid import MAX_AREA_KM2, Grid, utm_crs
from server.imagery.scenes import reflectance_offset
from server.imagery.stac import SceneQuery, search_api, seasonal_windows

FIXTURES = Path(__file__).parents[2] / "fixtures" / "stac"
BOULDER = (-105.1019, 40.1672)


@pytest.fixture(scope="module")
def vcr_config():
    # Bodies differ (our query adds a cloud filter); method and path identify the calls.
    return {"record_mode": "none", "match_on": ["method", "scheme", "host", "path"]}


@pytest.fixture(scope="module")
def vcr_cassette_dir():
    return str(FIXTURES)


@pytest.mark.block_network
@pytest.mark.vcr("earth_search_v1_search.yaml")
def test_search_replays_recorded_earth_search_traffic():
    day = dt.datetime(2023, 10, 8, tzinfo=dt.UTC)
    query = SceneQuery(
        aoi={"type": "Point", "coordinates": list(BOULDER)},
        windows=[(day, day + dt.timedelta(hours=23, minutes=59, seconds=59))],
        max_cloud_cover=50,
    )
    items = search_api(query)
    ids = [item.id for item in items]
    assert "S2A_13TDE_20231008_0_L2A" in ids
    s2 = next(i for i in items if i.id == "S2A_13TDE_20231008_0_L2A")
    assert {"green", "nir", "scl"} <= set(s2.assets)
    band = s2.assets["green"].extra_fields["raster:bands"][0]
    assert band["scale"] == pytest.approx(1e-4)
    assert band["offset"] == pytest.approx(-0.1)


def test_point_aoi_is_refused_for_grids():
    with pytest.raises(ImageryError, match="point with no area"):
        Grid.for_area({"type": "Point", "coordinates": list(BOULDER)})


def test_seasonal_windows_cover_each_year():
    windows = seasonal_windows(range(2018, 2023), month=6, day=1, days=30)
    assert len(windows) == 5
    assert windows[0][0] == dt.datetime(2018, 6, 1, tzinfo=dt.UTC)
    assert windows[-1][1].date() == dt.date(2022, 6, 30)
    with pytest.raises(ImageryError, match="no years"):
        seasonal_windows([])


def test_grid_is_local_utm_at_10m_and_snapped():
    grid = Grid.for_area([-105.2, 40.1, -105.1, 40.2])
    assert grid.crs == utm_crs(-105.15, 40.15) == utm_crs(-105.0, 40.0)
    assert grid.crs.to_epsg() == 32613
    assert grid.resolution_m == 10
    assert grid.transform.c % 10 == 0 and grid.transform.f % 10 == 0
    assert 800 < grid.width < 900 and 1100 < grid.height < 1130
    lon, lat = -105.15, 40.15
    row, col = grid.to_pixel(lon, lat)
    lons, lats = grid.to_lonlat([int(row)], [int(col)])
    assert lons[0] == pytest.approx(lon, abs=2e-4) and lats[0] == pytest.approx(lat, abs=2e-4)


def test_bad_areas_are_named():
    with pytest.raises(ImageryError, match="west < east"):
        Grid.for_area([10, 0, 5, 1])
    with pytest.raises(ImageryError, match=f"limit of {MAX_AREA_KM2:,.0f} km2"):
        Grid.for_area([0, 0, 2, 2])


def test_reflectance_offset_follows_baseline_then_data():
    item = pystac.Item.from_file(str(FIXTURES / "S2A_13TDE_20231008_0_L2A.json"))
    dn = np.array([1200, 1500, 3000], dtype=np.float32)
    assert float(item.properties["s2:processing_baseline"]) >= 4
    assert reflectance_offset(item, "green", dn, 1e-4) == pytest.approx(-0.1)
    # Without a baseline, a stated offset that makes dark water negative is dropped.
    del item.properties["s2:processing_baseline"]
    assert reflectance_offset(item, "green", np.array([150, 300, 900], np.float32), 1e-4) == 0
    assert reflectance_offset(item, "green", dn, 1e-4) == pytest.approx(-0.1)
