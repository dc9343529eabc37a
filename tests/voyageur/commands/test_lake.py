"""`voyageur lake mask`, `lake graph` and `lake build` as a user runs them."""

from __future__ import annotations

import json

import numpy as np
import pytest
import rasterio

from tests.fixtures import FIXTURES
from tests.fixtures.cli import voyageur

ABERYSTWYTH = FIXTURES / "sentinel2" / "aberystwyth_20210527_s2_subset.tif"


def test_water_mask_on_a_real_scene(tmp_path):
    out = tmp_path / "prob.tif"
    run = voyageur(
        "lake", "mask", str(ABERYSTWYTH), "--green-band", "2", "--nir-band", "7", "--out", str(out)
    )
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    assert summary["scenes"] == 1 and 0.08 < summary["water_fraction"] < 0.2
    with rasterio.open(out) as src, rasterio.open(ABERYSTWYTH) as scene:
        assert src.dtypes[0] == "float32"
        assert (src.crs, src.transform, src.shape) == (scene.crs, scene.transform, scene.shape)
        prob = src.read(1)
    assert set(np.unique(prob[np.isfinite(prob)])) <= {0.0, 1.0}  # one scene: its 0/1 mask


def test_swir_band_makes_the_joint_mask(tmp_path):
    args = ["lake", "mask", str(ABERYSTWYTH), "--green-band", "2", "--nir-band", "7"]
    plain = json.loads(voyageur(*args, "--out", str(tmp_path / "a.tif")).stdout)
    run = voyageur(*args, "--swir-band", "9", "--out", str(tmp_path / "b.tif"))
    assert run.returncode == 0, run.stderr
    joint = json.loads(run.stdout)
    assert (plain["methods"], joint["methods"]) == (["mixture"], ["joint"])
    assert joint["water_pixels"][0] > plain["water_pixels"][0] + 1000  # the coast NDWI misses
    assert len(joint["mndwi_thresholds"]) == 1
    bad = voyageur(*args, "--swir-band", "11", "--out", str(tmp_path / "c.tif"))
    assert bad.returncode == 2
    assert "--swir-band 11 does not exist (bands are numbered from 1)" in bad.stderr


def test_water_mask_errors_name_the_problem(tmp_path):
    run = voyageur(
        "lake",
        "mask",
        str(ABERYSTWYTH),
        "--green-band",
        "2",
        "--nir-band",
        "12",
        "--out",
        str(tmp_path / "p.tif"),
    )
    assert run.returncode == 2
    assert "has 10 bands; --nir-band 12 does not exist" in run.stderr
    other = tmp_path / "shifted.tif"
    with rasterio.open(ABERYSTWYTH) as src:
        profile = src.profile | {"transform": src.transform @ src.transform.translation(5, 0)}
        data = src.read()
    with rasterio.open(other, "w", **profile) as dst:
        dst.write(data)
    run = voyageur(
        "lake",
        "mask",
        str(ABERYSTWYTH),
        str(other),
        "--green-band",
        "2",
        "--nir-band",
        "7",
        "--out",
        str(tmp_path / "p.tif"),
    )
    assert run.returncode == 2 and "is on a different grid" in run.stderr
    empty = tmp_path / "empty.tif"
    with rasterio.open(empty, "w", **(profile | {"transform": src.transform})) as dst:
        dst.write(np.zeros_like(data))
    run = voyageur(
        "lake",
        "mask",
        str(empty),
        "--green-band",
        "2",
        "--nir-band",
        "7",
        "--out",
        str(tmp_path / "p.tif"),
    )
    assert run.returncode == 2 and "no valid pixels" in run.stderr
    missing = voyageur(
        "lake",
        "mask",
        str(tmp_path / "nope.tif"),
        "--green-band",
        "2",
        "--nir-band",
        "7",
        "--out",
        str(tmp_path / "p.tif"),
    )
    assert missing.returncode == 2 and "no such raster file" in missing.stderr


def test_lake_build_chains_fetch_mask_graph(synthetic_lake, tmp_path):
    truth = synthetic_lake.truth
    out = tmp_path / "out"
    args = [
        "lake",
        "build",
        "--catalog",
        str(synthetic_lake.catalog),
        "--bbox",
        ",".join(str(v) for v in truth["bbox"]),
        "--years",
        "2019-2022",
        "--max-cloud",
        "90",
        "--start",
        ",".join(map(str, truth["start"])),
        "--out-dir",
        str(out),
    ]
    for target in truth["targets"]:
        args += ["--target", ",".join(map(str, target))]
    run = voyageur(*args)
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    assert summary["scenes_used"] == 11 and summary["dropped"] == 1
    assert summary["pinch_edges"] == 1 and summary["windy_edges"] >= 1
    for name in (
        "water_probability.tif",
        "scenes.json",
        "instance.json",
        "graph.geojson",
        "graph.png",
        "water_probability.png",
    ):
        assert (out / name).exists(), name
    scenes = json.loads((out / "scenes.json").read_text())
    assert all("offsets" in s and "item" in s for s in scenes["scenes"])
    solved = voyageur("plan", "solve", str(out / "instance.json"))
    assert solved.returncode == 0 and json.loads(solved.stdout)["status"] == "exact"
    # The graph can be rebuilt from the probability raster alone.
    again = voyageur(
        "lake",
        "graph",
        "--water",
        str(out / "water_probability.tif"),
        "--start",
        "0,0",
        "--target",
        "1,1",
        "--out-dir",
        str(tmp_path / "g"),
    )
    assert again.returncode == 2 and "start (0.000000, 0.000000) lies outside" in again.stderr


@pytest.mark.parametrize(
    ("point", "why"),
    [
        ("east", "give LON,LAT in degrees"),
        # The command line and the API share one LonLat type (`shared.inputs`).
        ("7.05,95", "longitude within ±180, latitude within ±90"),
        ("200,46.2", "longitude within ±180, latitude within ±90"),
        ("nan,46.2", "longitude within ±180, latitude within ±90"),
    ],
)
def test_bad_coordinates_are_named(tmp_path, point, why):
    run = voyageur(
        "lake", "graph", "--water", "x.tif", "--start", point, "--target", "1,1",
        "--out-dir", str(tmp_path),
    )  # fmt: skip
    assert run.returncode == 2 and f"--start '{point}': {why}" in run.stderr
