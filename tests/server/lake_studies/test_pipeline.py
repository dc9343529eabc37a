"""A lake study's parts on real outlines: the rendered scenes, the targets, one lake through
the whole pipeline, the local and Dask runs, the folder that resumes."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest
from shapely.geometry import Point, box, mapping

from server.imagery.rasters import read_probability
from server.imagery.stac import SceneQuery, seasonal_windows
from server.imagery.synthetic import write_outline_lake
from server.lake_studies.folder import StudyFolder
from server.lake_studies.lake import sample_targets, study_lake, sure_water
from server.lake_studies.outlines import OutlineError, box_km, select_lakes
from server.lake_studies.run import run_lakes
from server.lake_studies.spec import LakeStudySpec
from server.pipeline import fetch_water

SMALL: dict[str, Any] = {
    "target_sets": 2,
    "min_targets": 2,
    "max_targets": 4,
    "imagery": {"scenes": 6},
}


def small(**fields: Any) -> LakeStudySpec:
    """A study of two small target sets per lake, on six scenes: quick, every step."""
    return LakeStudySpec.model_validate({**SMALL, **fields})


def _collection(*geometries, names=None):
    return {
        "type": "FeatureCollection",
        "features": [
            {"type": "Feature", "properties": {"name": (names or {}).get(i)}, "geometry": g}
            for i, g in enumerate(geometries)
        ],
    }


def test_the_bundled_set_keeps_the_lakes_of_1_to_10_km():
    lakes = select_lakes(LakeStudySpec())
    assert len(lakes) == 185  # of Natural Earth's 1,200 North American outlines
    for lake in lakes:
        width, height = box_km(lake.outline)
        assert 1 <= width <= 10 and 1 <= height <= 10
    assert [lake.index for lake in lakes] == list(range(185))


@pytest.mark.parametrize(
    ("lakes", "message"),
    [
        ({"type": "Feature"}, "expected a GeoJSON FeatureCollection"),
        (_collection(mapping(Point(7.0, 46.0))), "feature 0 is a Point, not a polygon"),
        (_collection(mapping(box(7.0, 46.0, 7.001, 46.001))), "none of the 1 outlines"),
        (_collection(mapping(box(700.0, 46.0, 700.05, 46.05))), "give the outlines in WGS84"),
    ],
)
def test_unusable_outlines_are_named(lakes, message):
    with pytest.raises(OutlineError, match=message):
        select_lakes(LakeStudySpec(lakes=lakes))


def test_an_unknown_bundled_set_names_the_sets():
    with pytest.raises(ValueError, match="the sets are natural-earth-north-america"):
        LakeStudySpec(lakes="ontario")


@pytest.fixture(scope="module")
def berg_lake(tmp_path_factory):
    """The first bundled lake rendered and masked: its truth and water probability."""
    lake = select_lakes(LakeStudySpec(max_lakes=1))[0]
    out = tmp_path_factory.mktemp("berg")
    rendered = write_outline_lake(lake.outline, out / "render", scenes=10, seed=4)
    query = SceneQuery(
        aoi=list(rendered.grid.wgs84_bounds()),
        windows=seasonal_windows([2018, 2019, 2020, 2021, 2022], 6, 1, 30),
        max_cloud_cover=30,
    )
    fetched = fetch_water(query, out, catalog=rendered.catalog, resolution_m=20, figures=False)
    probability, grid = read_probability(out / "water_probability.tif")
    return rendered, fetched, probability, grid


def test_low_water_closes_each_gap_as_often_as_the_scenes_say(berg_lake):
    rendered, fetched, probability, grid = berg_lake
    # The mostly cloudy last scene is dropped, as a real search drops it.
    assert fetched["scenes_used"] == 9
    assert rendered.truth["passages"], "no bar was placed"
    used = [rendered.truth["scenes"].index(s["item"]) for s in fetched["scenes"]]
    for passage in rendered.truth["passages"]:
        row, col = (int(v) for v in grid.to_pixel(*passage["gap"]))
        # The centre of the gap is water in the scenes whose low water leaves it open, among
        # the scenes that saw it (not under a cloud).
        seen = [passage["states"][i] for i in used if passage["states"][i] != "hidden"]
        expected = seen.count("open") / len(seen)
        assert probability[row, col] == pytest.approx(expected, abs=1e-6)
    # The outline's open water is sure water; the land round it never is.
    assert np.nanmax(probability) == 1.0 and np.nanmin(probability) == 0.0


def test_targets_lie_on_sure_water_apart_and_the_start_near_the_shore(berg_lake):
    _, _, probability, grid = berg_lake
    sure = sure_water(probability, 0.9)
    start, targets = sample_targets(sure, grid, 8, np.random.default_rng(1), 200.0)
    points = [start, *targets]
    pixels = [tuple(int(v) for v in grid.to_pixel(*p)) for p in points]
    assert all(sure[r, c] for r, c in pixels)
    xy = np.array(grid.to_xy([r for r, _ in pixels], [c for _, c in pixels])).T
    gaps = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    assert gaps[np.triu_indices(len(points), 1)].min() >= 200.0 - 2 * grid.resolution_m
    from scipy import ndimage

    inland = ndimage.distance_transform_edt(sure) * grid.resolution_m
    assert 30.0 <= inland[pixels[0]] <= 120.0


def test_targets_that_do_not_fit_are_refused_in_words(berg_lake):
    _, _, probability, grid = berg_lake
    sure = sure_water(probability, 0.9)
    with pytest.raises(ValueError, match="of 12 targets fit on the sure water 50000 m apart"):
        sample_targets(sure, grid, 12, np.random.default_rng(1), 50_000.0)


def test_a_lake_goes_through_the_whole_pipeline(tmp_path):
    spec = small(max_lakes=1)
    (lake,) = select_lakes(spec)
    result = study_lake(lake, spec, tmp_path)
    assert result["status"] == "done", result
    assert [s["targets"] for s in result["sets"]] == [2, 4]
    for entry in result["sets"]:
        assert entry["status"] == "ok" and entry["solver_status"] == "exact"
        # Every method against the privileged planner; PCCTP-AO* is optimal on each instance.
        for method in ("greedy", "tsp", "cr"):
            assert entry[f"{method}_cost_m"] >= entry["pcctp_cost_m"] - 1e-6
        assert entry["pcctp_regret_m"] >= -1e-6
        assert entry["pinch_edges"] + entry["windy_edges"] > 0
        assert entry["stored"]["policy"]["root"]
    # The rendered scenes and their cache are gone; the water probability stays.
    folder = tmp_path / "lake-0000"
    assert (folder / "water_probability.tif").exists()
    assert not (folder / "render").exists() and not (folder / "scenes").exists()


def test_a_lake_with_no_sure_water_fails_with_its_reason_and_the_study_goes_on(tmp_path):
    # A 20 m wide L of water, 1.5 km a side: low water dries it in most scenes.
    thin = box(-79.0, 45.0, -78.981, 45.00018).union(box(-78.98125, 45.0, -78.981, 45.0135))
    lakes = _collection(mapping(thin), select_lakes(LakeStudySpec(max_lakes=1))[0].geojson)
    spec = small(lakes=lakes)
    results: list[dict[str, Any]] = []
    run_lakes(select_lakes(spec), spec, tmp_path, results.append, processes=1)
    by_index = {r["index"]: r for r in results}
    assert by_index[0]["status"] == "failed"
    assert "no sure water" in by_index[0]["reason"] or "no target set" in by_index[0]["reason"]
    assert by_index[1]["status"] == "done"


def test_dask_workers_and_local_processes_give_the_same_study(tmp_path):
    from distributed import Client, LocalCluster

    spec = small(max_lakes=2)
    lakes = select_lakes(spec)
    local: list[dict[str, Any]] = []
    on_dask: list[dict[str, Any]] = []
    run_lakes(lakes, spec, tmp_path / "local", local.append, processes=2)
    with (
        LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster,
        Client(cluster) as client,
    ):
        run_lakes(lakes, spec, tmp_path / "dask", on_dask.append, scheduler=client)

    def costs(results):
        return {
            (r["index"], s["set"]): [s[f"{m}_cost_m"] for m in ("pcctp", "greedy", "tsp", "cr")]
            for r in results
            for s in r["sets"]
        }

    assert len(costs(local)) == 4
    assert costs(on_dask) == costs(local)


def test_a_study_folder_resumes_without_redoing_a_lake(tmp_path):
    spec = small(max_lakes=2)
    lakes = select_lakes(spec)
    folder = StudyFolder(tmp_path, spec)
    run_lakes(lakes[:1], spec, tmp_path, folder.record, processes=1)  # then "a crash"
    first = tmp_path / "lakes" / "lake-0000.json"
    written = first.stat().st_mtime_ns
    again = StudyFolder(tmp_path, spec)
    assert [lake.index for lake in again.todo(lakes)] == [1]
    run_lakes(again.todo(lakes), spec, tmp_path, again.record, processes=1)
    summary = again.finish(len(lakes))
    assert first.stat().st_mtime_ns == written
    assert summary["lakes_done"] == 2 and summary["instances"] == 4
    table = (tmp_path / "study.csv").read_text().splitlines()
    assert len(table) == 5 and table[0].startswith("lake_index,lake,set,targets")
    import pyarrow.parquet as pq

    parquet = pq.read_table(tmp_path / "study.parquet")
    assert parquet.num_rows == 4 and "pcctp_regret_m" in parquet.column_names
    assert (tmp_path / "study.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    features = json.loads((tmp_path / "lakes.geojson").read_text())["features"]
    assert [f["properties"]["status"] for f in features] == ["done", "done"]
    # A policy beside each set's instance, for `voyageur plan check`.
    assert (tmp_path / "lake-0001" / "set-1" / "policy.json").exists()


def test_a_folder_refuses_a_study_with_other_settings(tmp_path):
    StudyFolder(tmp_path, LakeStudySpec(max_lakes=2))
    with pytest.raises(ValueError, match="holds a study with other settings"):
        StudyFolder(tmp_path, LakeStudySpec(max_lakes=3))
