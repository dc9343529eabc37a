"""The lake graph finds the pinch points and windy crossings that were put into the lake."""

from __future__ import annotations

import math

import numpy as np
import pytest
from affine import Affine
from rasterio.crs import CRS

from server.errors import GraphError
from server.graph.build import build_graph
from server.imagery.grid import Grid
from server.imagery.scenes import read_scenes
from server.imagery.stac import SceneQuery, search_catalog, seasonal_windows
from server.water import ndwi, water_mask, water_probability
from shared.planning.instance import Instance
from shared.planning.solve import SolveStatus, solve


@pytest.fixture(scope="module")
def lake_water(synthetic_lake):
    truth = synthetic_lake.truth
    query = SceneQuery(
        aoi=truth["bbox"], windows=seasonal_windows(range(2019, 2023)), max_cloud_cover=90
    )
    grid = Grid.for_area(truth["bbox"])
    scenes, _ = read_scenes(search_catalog(query, synthetic_lake.catalog), grid)
    prob, _ = water_probability([water_mask(ndwi(s.green, s.nir), s.valid) for s in scenes])
    return prob, grid


@pytest.fixture(scope="module")
def lake_graph(synthetic_lake, lake_water):
    prob, grid = lake_water
    truth = synthetic_lake.truth
    return build_graph(prob, grid, tuple(truth["start"]), [tuple(t) for t in truth["targets"]])


def metres(a, b):
    lat = math.radians((a[1] + b[1]) / 2)
    return math.hypot((a[0] - b[0]) * 111_320 * math.cos(lat), (a[1] - b[1]) * 110_540)


def test_the_strait_is_one_pinch_point_with_its_probability(synthetic_lake, lake_graph):
    pinches = [e for e in lake_graph.edges if e.kind == "pinch"]
    assert len(pinches) == 1
    edge = pinches[0]
    truth = synthetic_lake.truth["strait"]
    assert edge.p_block == pytest.approx(truth["p_block"], abs=0.02)
    ends = [(lake_graph.nodes[i]["lon"], lake_graph.nodes[i]["lat"]) for i in (edge.u, edge.v)]
    strait_ends = [tuple(truth["from"]), tuple(truth["to"])]
    for end in ends:
        assert min(metres(end, s) for s in strait_ends) < 60
    assert edge.cost == pytest.approx(metres(*strait_ends), rel=0.25)


def test_windy_crossings_keep_a_sheltered_way_round(lake_graph):
    windy = [e for e in lake_graph.edges if e.kind == "windy"]
    assert 1 <= len(windy) <= 4
    assert all(e.p_block == pytest.approx(0.1) for e in windy)
    det: dict[int, dict[int, float]] = {}
    for e in lake_graph.edges:
        if e.p_block == 0:
            det.setdefault(e.u, {})[e.v] = e.cost
            det.setdefault(e.v, {})[e.u] = e.cost
    for e in windy:
        # The way round through the waypoint is longer than the crossing, and exists.
        rounds = [
            det[e.u][w] + det[w][e.v]
            for w in det.get(e.u, {})
            if e.v in det.get(w, {}) and lake_graph.nodes[w]["role"] == "waypoint"
        ]
        assert rounds and min(rounds) > e.cost
        assert lake_graph.windy_area[e.pixels[len(e.pixels) // 2]] or any(
            lake_graph.windy_area[p] for p in e.pixels
        )


def test_instance_is_valid_and_solvable(lake_graph):
    instance = Instance.parse(lake_graph.instance())
    pairs = [frozenset((e.u, e.v)) for e in instance.edges]
    assert len(pairs) == len(set(pairs))
    result = solve(instance)
    assert result.status is SolveStatus.EXACT
    assert result.dropped_targets == []
    assert result.expected_cost is not None and result.expected_cost > 0


def test_geojson_has_nodes_and_geotagged_paths(synthetic_lake, lake_graph):
    features = lake_graph.geojson()["features"]
    points = [f for f in features if f["geometry"]["type"] == "Point"]
    lines = [f for f in features if f["geometry"]["type"] == "LineString"]
    assert len(points) == len(lake_graph.nodes) and len(lines) == len(lake_graph.edges)
    west, south, east, north = synthetic_lake.truth["bbox"]
    for f in lines:
        for lon, lat in f["geometry"]["coordinates"]:
            assert west - 0.01 < lon < east + 0.01 and south - 0.01 < lat < north + 0.01
        assert {"kind", "p_block", "cost_m"} <= set(f["properties"])


def test_point_on_land_is_named(lake_water, synthetic_lake):
    prob, grid = lake_water
    west, south, _, _ = synthetic_lake.truth["bbox"]
    with pytest.raises(GraphError, match=r"target 1 .* m from sure water"):
        build_graph(
            prob, grid, tuple(synthetic_lake.truth["start"]), [(west + 0.001, south + 0.001)]
        )


def u_shaped_lake(strait_probability: float, gap: int = 4) -> tuple[np.ndarray, Grid]:
    """Two arms of a U joined at the bottom; a strip of uncertain water across the top."""
    prob = np.zeros((120, 120), np.float32)
    prob[10:110, 10:40] = 1.0
    prob[10:110, 40 + gap : 70 + gap] = 1.0
    prob[90:110, 10 : 70 + gap] = 1.0
    prob[20:23, 40 : 40 + gap] = strait_probability
    grid = Grid(CRS.from_epsg(32633), Affine(10, 0, 500_000, 0, -10, 5_000_000), 120, 120)
    return prob, grid


def test_shortcut_across_a_peninsula_is_found():
    prob, grid = u_shaped_lake(0.7)
    lons, lats = grid.to_lonlat([20, 20], [25, 55])
    graph = build_graph(prob, grid, (lons[0], lats[0]), [(lons[1], lats[1])], {"windy_p_block": 0})
    pinches = [e for e in graph.edges if e.kind == "pinch"]
    assert len(pinches) == 1
    assert pinches[0].p_block == pytest.approx(0.3, abs=1e-3)
    result = solve(graph.instance())
    # Worth trying the strait: cheaper on average than the long way round both ways.
    assert result.policy is not None and "attempt" in result.policy["root"]


def test_uncertain_water_that_shortens_nothing_is_not_an_edge():
    prob, grid = u_shaped_lake(0.7, gap=4)
    prob[20:23, 40:44] = 0.0
    prob[100:103, 40:44] = 0.7  # beside the bottom of the U, which is sure water already
    lons, lats = grid.to_lonlat([20, 20], [25, 55])
    graph = build_graph(prob, grid, (lons[0], lats[0]), [(lons[1], lats[1])])
    assert [e for e in graph.edges if e.p_block > 0] == []


def test_thresholds_are_checked():
    prob, grid = u_shaped_lake(0.7)
    with pytest.raises(GraphError, match="stochastic_threshold must be below"):
        build_graph(prob, grid, (0, 0), [], {"stochastic_threshold": 0.95})
    with pytest.raises(GraphError, match="no water is sure"):
        build_graph(np.zeros_like(prob), grid, (0, 0), [])


@pytest.fixture(scope="module")
def canal_water(tmp_path_factory):
    """The live demo's lake (a canal round the north), its scenes averaged as a run does."""
    from server.imagery.synthetic import write_synthetic_lake
    from server.jobs.params import SceneSearch
    from server.pipeline import fetch_water

    folder = tmp_path_factory.mktemp("canal")
    lake = write_synthetic_lake(folder / "lake", size=300, scenes=12, seed=3, canal=True)
    query = SceneSearch(years=[2019, 2020, 2021, 2022], max_cloud_cover=90)
    fetch_water(query.scene_query(lake.truth["bbox"]), folder / "run", catalog=lake.catalog)
    return lake.truth, folder / "run" / "water_probability.tif"


def test_twelve_targets_give_one_edge_per_pair_of_nodes(canal_water):
    # Two ways round windy water from one node turned at the same corner; both were split
    # there, so that node and the corner had two edges and the solver refused the instance
    # ("duplicate edge between 9 and 17"). Each split now takes a pixel no node holds.
    from server.imagery.rasters import read_probability
    from voyageur.plan_latency import spread_targets

    truth, water = canal_water
    prob, grid = read_probability(water)
    targets = [(lon, lat) for lon, lat in spread_targets(water, truth["start"], 12)]
    graph = build_graph(prob, grid, truth["start"], targets)
    pairs = [frozenset((e.u, e.v)) for e in graph.edges]
    assert len(pairs) == len(set(pairs)) and all(len(p) == 2 for p in pairs)
    assert sum(e.kind == "windy" for e in graph.edges) >= 2  # the case that split twice
    Instance.parse(graph.instance())
