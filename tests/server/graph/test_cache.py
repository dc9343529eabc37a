"""A plan after a moved target reuses the paths the last plan found, and is the same graph."""

from __future__ import annotations

import json

import numpy as np
import pytest

from server.graph.build import GraphParameters, build_graph
from server.graph.cache import PathCache
from tests.server.graph.test_build import lake_water  # noqa: F401  (a fixture)

PARAMS = GraphParameters().model_dump_json()


def _same(a, b) -> bool:
    return a.instance() == b.instance() and a.geojson() == b.geojson()


def _moved(targets, k, d_lon=2e-4):
    out = [list(t) for t in targets]
    out[k][0] += d_lon  # about 15 m east
    return [tuple(t) for t in out]


def test_a_cached_build_is_the_graph_a_fresh_build_makes(synthetic_lake, lake_water, tmp_path):  # noqa: F811
    prob, grid = lake_water
    truth = synthetic_lake.truth
    start = tuple(truth["start"])
    first = PathCache.open(tmp_path, prob, PARAMS)
    build_graph(prob, grid, start, [tuple(t) for t in truth["targets"]], None, first)
    first.save()
    assert first.reused == 0 and first.searched > 0
    for k in range(len(truth["targets"])):
        cache = PathCache.open(tmp_path, prob, PARAMS)  # as the next job finds it on disk
        targets = _moved(truth["targets"], k)
        cached = build_graph(prob, grid, start, targets, None, cache)
        cache.save()
        assert _same(cached, build_graph(prob, grid, start, targets))
        # Only the ways from the moved target were searched again.
        assert 0 < cache.searched <= len(cached.nodes) - 1
        assert cache.reused + cache.searched == first.searched


def test_another_raster_or_other_parameters_never_share_paths(lake_water, tmp_path):  # noqa: F811
    prob, _ = lake_water
    base = PathCache.open(tmp_path, prob, PARAMS)
    base.sure[((0, 0), (1, 1))] = [(0, 0), (1, 1)]
    base.save()
    assert PathCache.open(tmp_path, prob, PARAMS).sure == base.sure
    wetter = np.where(np.isnan(prob), prob, np.clip(prob + 0.01, 0, 1)).astype(prob.dtype)
    assert PathCache.open(tmp_path, wetter, PARAMS).sure == {}
    other = GraphParameters(smoothing_iterations=10).model_dump_json()
    assert PathCache.open(tmp_path, prob, other).sure == {}


@pytest.mark.parametrize("content", ["", "{not json", json.dumps({"version": 1, "sure": 3})])
def test_an_unreadable_cache_is_ignored_and_rewritten(
    synthetic_lake,
    lake_water,  # noqa: F811
    tmp_path,
    content,
    caplog,
):
    prob, grid = lake_water
    truth = synthetic_lake.truth
    cache = PathCache.open(tmp_path, prob, PARAMS)
    assert cache.file is not None
    cache.file.write_text(content)  # a disk that filled up, a hand edit
    broken = PathCache.open(tmp_path, prob, PARAMS)
    assert broken.sure == {} and broken.pinches is None
    assert "unreadable graph cache" in caplog.text
    graph = build_graph(
        prob, grid, tuple(truth["start"]), [tuple(t) for t in truth["targets"]], None, broken
    )
    broken.save()
    assert _same(
        graph, build_graph(prob, grid, tuple(truth["start"]), [tuple(t) for t in truth["targets"]])
    )
    assert PathCache.open(tmp_path, prob, PARAMS).sure == broken.sure
