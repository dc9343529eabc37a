"""`voyageur bench api` loads a real server process route family by route family and reports
what a reader of docs/benchmarks.md needs: percentiles, errors, the probe, memory."""

from __future__ import annotations

import asyncio
from concurrent.futures import ThreadPoolExecutor

import pytest

from shared.errors import ConfigError
from shared.planning.instance import Instance
from tests.fixtures.instances import reference_cases
from voyageur.loadtest import bench_api

pytestmark = pytest.mark.slow


async def _from_a_running_loop(instance):
    return bench_api(
        instance, families=("policy", "states", "live"), clients=(4,), duration_s=1, states=20
    )


def test_the_api_bench_reports_each_family_with_its_probe():
    """Called where an event loop already runs (a notebook; a test process driving a browser
    with Playwright), its own asyncio clients once failed: asyncio.run() cannot be called
    from a running event loop."""
    instance = Instance.parse(dict(reference_cases())["toy_one_shortcut"])
    with ThreadPoolExecutor(max_workers=1) as pool:  # a thread whose event loop is running
        result = pool.submit(asyncio.run, _from_a_running_loop(instance)).result()
    assert result["database"] == "sqlite"
    runs = {run["family"]: run for run in result["runs"]}
    assert set(runs) == {"policy", "states", "live"}
    for family in ("policy", "states"):
        run = runs[family]
        assert run["requests"] > 0 and run["errors"] == 0, run
        latency = run["latency_ms"]
        assert 0 < latency["median"] <= latency["p90"] <= latency["p99"] <= latency["max"]
        assert run["probe"]["requests"] > 0 and run["probe"]["failures"] == 0
        assert run["first_after_ms"] is not None
        assert run["server_rss_mb"] > 0
    live = runs["live"]
    assert live["deliveries"] == 4 * live["posts"] and live["missed"] == 0, live


def test_unknown_route_families_are_named():
    instance = Instance.parse(dict(reference_cases())["toy_one_shortcut"])
    with pytest.raises(ConfigError, match="unknown route families \\['policies'\\]"):
        bench_api(instance, families=("policies",))


def test_bench_api_hands_its_options_to_the_load_test(monkeypatch):
    """`voyageur bench api --duration-s` was once accepted and dropped: the load ran its
    default 10 s whatever was asked."""
    from tests.fixtures.cli import voyageur
    from voyageur import loadtest

    asked = {}

    def record(instance, **options):
        asked.update(options)
        return {"runs": []}

    monkeypatch.setattr(loadtest, "bench_api", record)
    run = voyageur(
        "bench",
        "api",
        "--duration-s",
        "3",
        "--clients",
        "7",
        "--clients",
        "9",
        "--family",
        "areas",
        "--api-processes",
        "1",
    )
    assert run.returncode == 0, run.stderr
    assert asked["duration_s"] == 3 and asked["clients"] == (7, 9)
    assert asked["families"] == ("areas",) and asked["server_processes"] == 1
