"""Reading scenes from a local static catalogue: the same code path as the API."""

from __future__ import annotations

import numpy as np
import pytest

from server.imagery.grid import Grid
from server.imagery.scenes import SceneCache, read_scenes
from server.imagery.stac import SceneQuery, search_catalog, seasonal_windows


def query(lake, **kw):
    return SceneQuery(
        aoi=lake.truth["bbox"],
        windows=seasonal_windows(range(2019, 2023)),
        max_cloud_cover=kw.pop("max_cloud_cover", 90),
        **kw,
    )


def test_catalog_search_filters_windows_and_cloud(synthetic_lake):
    everything = search_catalog(query(synthetic_lake), synthetic_lake.catalog)
    assert len(everything) == 12
    clear = search_catalog(query(synthetic_lake, max_cloud_cover=5), synthetic_lake.catalog)
    assert 0 < len(clear) < 12
    assert all(i.properties["eo:cloud_cover"] < 5 for i in clear)
    june_2020 = SceneQuery(
        aoi=synthetic_lake.truth["bbox"], windows=seasonal_windows([2020]), max_cloud_cover=90
    )
    found = search_catalog(june_2020, synthetic_lake.catalog)
    assert found and all(i.datetime is not None and i.datetime.year == 2020 for i in found)


def test_mostly_cloudy_scene_is_dropped_and_offsets_follow_baseline(synthetic_lake, tmp_path):
    items = search_catalog(query(synthetic_lake), synthetic_lake.catalog)
    grid = Grid.for_area(synthetic_lake.truth["bbox"])
    scenes, dropped = read_scenes(items, grid, SceneCache(tmp_path))
    assert [d["item"] for d in dropped] == [synthetic_lake.truth["cloudy_scene_dropped"]]
    assert len(scenes) == 11
    for scene, item in zip(scenes, [i for i in items if i.id != dropped[0]["item"]], strict=True):
        baseline = float(item.properties["s2:processing_baseline"])
        assert scene.provenance["offsets"]["green"] == (-0.1 if baseline >= 4 else 0.0)
        # Whatever the baseline, open water reads as dark water reflectance (~0.07 green).
        water = scene.green[scene.valid & (scene.nir < 0.1)]
        assert np.median(water) == pytest.approx(0.07, abs=0.01)


def test_swir16_is_read_at_20_m_onto_the_grid_for_mndwi(synthetic_lake, tmp_path):
    items = search_catalog(query(synthetic_lake), synthetic_lake.catalog)
    assert all("swir16" in item.assets for item in items)
    grid = Grid.for_area(synthetic_lake.truth["bbox"])
    scene, _ = SceneCache(tmp_path).read(items[0], grid)
    assert scene.swir is not None and scene.scl_water is not None
    open_water = scene.valid & scene.scl_water & (scene.nir < 0.1)
    land = scene.valid & ~scene.scl_water & (scene.nir > 0.2)
    # Black over water, bright over vegetation, after scale and the baseline's offset.
    assert np.median(scene.swir[open_water]) == pytest.approx(0.01, abs=0.01)
    assert np.median(scene.swir[land]) == pytest.approx(0.2, abs=0.02)
    assert scene.provenance["assets"]["swir16"].endswith("_swir16.tif")


def test_cache_returns_what_was_read(synthetic_lake, tmp_path):
    items = search_catalog(query(synthetic_lake), synthetic_lake.catalog)[:2]
    grid = Grid.for_area(synthetic_lake.truth["bbox"])
    cache = SceneCache(tmp_path)
    first, from_cache = cache.read(items[0], grid)
    assert not from_cache
    again, from_cache = cache.read(items[0], grid)
    assert from_cache
    np.testing.assert_array_equal(first.valid, again.valid)
    np.testing.assert_allclose(first.green, again.green, equal_nan=True)
    assert first.swir is not None and again.swir is not None
    np.testing.assert_allclose(first.swir, again.swir, equal_nan=True)
    assert first.scl_water is not None and again.scl_water is not None
    np.testing.assert_array_equal(first.scl_water, again.scl_water)
    assert again.provenance["item"] == items[0].id
    assert not list(tmp_path.glob("*.tmp*"))
