"""The API load benchmark runs against a real server process and reports its percentiles."""

from __future__ import annotations

import asyncio
from concurrent.futures import ThreadPoolExecutor

from shared.planning.instance import Instance
from tests.fixtures.instances import reference_cases
from voyageur.loadtest import bench_policy_reads


async def _from_a_running_loop(instance):
    return bench_policy_reads(
        instance, clients=4, requests_per_client=5, use_wrk=False, server_workers=1
    )


def test_policy_read_benchmark_reports_latencies():
    """Called where an event loop already runs (a notebook; a test process driving a browser
    with Playwright), its own asyncio clients once failed: asyncio.run() cannot be called
    from a running event loop."""
    instance = Instance.parse(dict(reference_cases())["toy_one_shortcut"])
    with ThreadPoolExecutor(max_workers=1) as pool:  # a thread whose event loop is running
        result = pool.submit(asyncio.run, _from_a_running_loop(instance)).result()
    assert result["requests"] == 20
    latency = result["latency_ms"]
    assert 0 < latency["median"] <= latency["p90"] <= latency["p99"] <= latency["max"]
    assert result["requests_per_s"] > 0


def test_bench_api_hands_its_options_to_the_load_test(monkeypatch):
    """`voyageur bench api --duration-s` was once accepted and dropped: the load ran its
    default 10 s whatever was asked."""
    from tests.fixtures.cli import voyageur
    from voyageur import loadtest

    asked = {}

    def record(instance, **options):
        asked.update(options)
        return {"requests": 0}

    monkeypatch.setattr(loadtest, "bench_policy_reads", record)
    run = voyageur("bench", "api", "--duration-s", "3", "--clients", "7", "--api-processes", "1")
    assert run.returncode == 0, run.stderr
    assert asked["duration_s"] == 3 and asked["clients"] == 7 and asked["server_workers"] == 1
