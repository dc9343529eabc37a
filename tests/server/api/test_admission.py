"""Admission control and the live feed, on their own: the order requests start in, the quick
refusal past the queue, and one database read for every watcher of a boat."""

from __future__ import annotations

import asyncio

import pytest

from server.api.admission import Admission, Overloaded, family_of
from server.live.hub import LiveHub, StateFeed
from tests.fixtures.aio import run_async


def test_waiters_are_served_one_family_at_a_time_in_turn():
    """A crowd on one family queued ahead of a single request on another delays it by one
    request, not by the crowd."""

    async def run() -> list[str]:
        admission = Admission(limit=1, max_waiting=100, max_wait_s=60)
        started: list[str] = []
        await admission.acquire("busy")  # the one running now

        async def request(family: str, name: str) -> None:
            await admission.acquire(family)
            started.append(name)
            admission.release()

        crowd = [asyncio.create_task(request("/v1/states", f"crowd {i}")) for i in range(5)]
        await asyncio.sleep(0)
        probe = asyncio.create_task(request("/v1/areas", "probe"))
        await asyncio.sleep(0)
        admission.release()
        await asyncio.gather(*crowd, probe)
        return started

    started = run_async(run())
    assert started.index("probe") == 1, started
    assert sorted(started) == sorted([*(f"crowd {i}" for i in range(5)), "probe"])


def test_past_the_queue_or_the_wait_a_request_is_refused_at_once():
    async def run() -> tuple[str, str, int]:
        admission = Admission(limit=1, max_waiting=1, max_wait_s=0.05)
        await admission.acquire("a")
        waiting = asyncio.create_task(admission.acquire("a"))
        await asyncio.sleep(0)
        with pytest.raises(Overloaded) as full:
            await admission.acquire("b")
        with pytest.raises(Overloaded) as late:
            await waiting
        admission.release()
        await asyncio.wait_for(admission.acquire("c"), 5)  # the slot came back
        return str(full.value), str(late.value), admission.refused

    full, late, refused = run_async(run())
    assert "waiting already" in full and "no room within" in late and refused == 2


def test_a_request_cancelled_while_it_waits_gives_no_slot_away():
    """A client that hangs up in the queue must neither keep its place nor lose a slot."""

    async def run() -> int:
        admission = Admission(limit=1, max_waiting=10, max_wait_s=60)
        await admission.acquire("a")
        gone = asyncio.create_task(admission.acquire("a"))
        await asyncio.sleep(0)
        gone.cancel()
        await asyncio.gather(gone, return_exceptions=True)
        admission.release()
        await asyncio.wait_for(admission.acquire("b"), 5)
        return admission.waiting

    assert run_async(run()) == 0


def test_route_families_are_the_first_two_path_segments():
    assert family_of("/v1/executions/4/states") == "/v1/executions"
    assert family_of("/v1/areas") == "/v1/areas"


def test_two_hundred_watchers_of_a_boat_share_one_read_per_state():
    """Each state a boat sent once meant one database read per watcher."""

    async def run() -> tuple[int, list[list[int]]]:
        hub = LiveHub(poll_s=3600)
        stored = [(seq, f'{{"seq": {seq}}}') for seq in range(10)]
        reads = 0

        async def read_after(seq: int) -> list[tuple[int, str]]:
            nonlocal reads
            reads += 1
            await asyncio.sleep(0)  # a database read lets the others in
            return [s for s in stored if s[0] > seq]

        got = await asyncio.gather(*(hub.newer(1, 9, read_after) for _ in range(200)))
        assert all(g == [] for g in got)
        stored.append((10, '{"seq": 10}'))
        hub.publish(1)
        got = await asyncio.gather(*(hub.newer(1, 9, read_after) for _ in range(200)))
        return reads, [[seq for seq, _ in g or []] for g in got]

    reads, seqs = run_async(run())
    assert reads == 2  # one when the feed opened, one for the state published
    assert all(s == [10] for s in seqs)


def test_a_feed_keeps_the_newest_states_and_says_when_it_no_longer_reaches_back():
    feed = StateFeed(high=-1)
    feed.add([(seq, str(seq)) for seq in range(StateFeed.KEEP + 10)])
    assert feed.covers(9) and not feed.covers(8)
    assert [seq for seq, _ in feed.after(StateFeed.KEEP + 7)] == [
        StateFeed.KEEP + 8,
        StateFeed.KEEP + 9,
    ]
