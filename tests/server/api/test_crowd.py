"""The server under a crowd: a real uvicorn process on loopback, a few hundred clients.

With 200 clients on one route the server once locked up for good: 40 worker threads waited
on 15 database connections held by requests that needed a thread to finish, no route
answered, and the first request after the load had no answer a minute later. Each test here
bounds its waits generously (a locked-up server never answers; a slow one answers late), so
its verdict does not hang on the machine's speed.
"""

from __future__ import annotations

import asyncio
from collections import Counter

import httpx
import pytest

from shared.planning.instance import load_instance
from tests.fixtures.aio import run_async
from voyageur.console import example_instance_path
from voyageur.loadtest import api_server, bench_database, seed_policy, seed_routes

pytestmark = pytest.mark.slow

CLIENTS = 200
ANSWER_S = 60.0  # no answer within this is a server that locked up


@pytest.fixture(scope="module")
def crowded():
    """A server with an execution of 300 states, on SQLite."""
    with bench_database(None) as (url, data_dir):
        seeded = seed_policy(url, load_instance(example_instance_path()))
        with api_server(url, data_dir) as (base, _pid):
            with httpx.Client(base_url=base, timeout=60) as client:
                seeded = seed_routes(client, seeded, states=300, areas=3)
            yield base, seeded


async def _crowd(base: str, path: str, headers: dict[str, str]) -> Counter[str]:
    """`CLIENTS` clients, three requests each, at once: what each answer was."""
    limits = httpx.Limits(max_connections=CLIENTS, max_keepalive_connections=CLIENTS)
    seen: Counter[str] = Counter()
    async with httpx.AsyncClient(
        base_url=base, limits=limits, timeout=ANSWER_S, headers=headers
    ) as client:

        async def one() -> None:
            for _ in range(3):
                try:
                    answer = await client.get(path)
                except httpx.TransportError as exc:  # a timeout, or a connection dropped
                    seen[f"no answer ({type(exc).__name__})"] += 1
                    continue
                busy = answer.status_code == 503 and "Retry-After" in answer.headers
                seen["busy" if busy else str(answer.status_code)] += 1

        await asyncio.gather(*(one() for _ in range(CLIENTS)))
    return seen


def test_a_crowd_on_one_route_gets_answers_and_starves_no_other(crowded):
    """Failed before admission control: every one of the 600 requests went unanswered."""
    base, seeded = crowded
    path = f"/v1/executions/{seeded.execution_id}/states"

    async def crowd_and_probe() -> tuple[Counter[str], int]:
        crowd = asyncio.create_task(_crowd(base, path, seeded.header("viewer")))
        await asyncio.sleep(0.5)  # the crowd is in
        async with httpx.AsyncClient(base_url=base, timeout=ANSWER_S) as probe:
            other = await probe.get("/v1/areas", headers=seeded.header("viewer"))
        return await crowd, other.status_code

    seen, probed = run_async(crowd_and_probe())
    assert set(seen) <= {"200", "busy"}, seen  # a 503 always says when to come back
    assert seen["200"] > 0, seen
    assert probed == 200
    after = httpx.get(f"{base}/v1/areas", headers=seeded.header("viewer"), timeout=ANSWER_S)
    assert after.status_code == 200


def test_a_history_is_paged(crowded):
    """A long history comes a page at a time, each page after the last one's seq."""
    base, seeded = crowded
    path = f"/v1/executions/{seeded.execution_id}/states"
    got, after = [], -1
    with httpx.Client(base_url=base, headers=seeded.header("viewer"), timeout=30) as client:
        while True:
            page = client.get(path, params={"after_seq": after, "limit": 128}).json()
            if not page:
                break
            assert len(page) <= 128
            got += [s["seq"] for s in page]
            after = page[-1]["seq"]
    assert got == list(range(300))
