"""Wakes the live streams of an execution when one of its states arrives in this process, and
reads its new states once for all of them.

Two hundred watchers of one boat once meant two hundred database reads for every state the
boat sent. A `StateFeed` keeps an execution's newest states in memory: when woken (or every
`POLL_S`, for states that reached another server process) the first watcher to ask reads
what is new, under a lock; the others take it from memory.
"""

from __future__ import annotations

import asyncio
import bisect
import time
from collections.abc import Awaitable, Callable

__all__ = ["LiveHub", "StateFeed"]

State = tuple[int, str]
"""A stored state: its seq and its JSON text."""
Reader = Callable[[int], Awaitable[list[State]]]


class StateFeed:
    """The newest states of one execution: every state with `floor < seq <= high` that is
    stored, in order of seq, once it has been read."""

    KEEP = 2000

    def __init__(self, high: int) -> None:
        self.floor = self.high = high
        self.states: list[State] = []
        self.seqs: list[int] = []
        self.lock = asyncio.Lock()
        self.read_generation = -1
        self.read_at = float("-inf")

    def covers(self, after_seq: int) -> bool:
        return after_seq >= self.floor

    def add(self, states: list[State]) -> None:
        for state in states:
            seq = state[0]
            if seq > self.high:
                self.states.append(state)
                self.seqs.append(seq)
                self.high = seq
        if len(self.states) > self.KEEP:
            cut = len(self.states) - self.KEEP
            self.floor = self.seqs[cut - 1]
            del self.states[:cut], self.seqs[:cut]

    def after(self, after_seq: int) -> list[State]:
        return self.states[bisect.bisect_right(self.seqs, after_seq) :]


class LiveHub:
    """One event per open stream, set when a state for its execution arrives; one feed per
    execution watched."""

    def __init__(self, poll_s: float = 1.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.poll_s = poll_s
        self._clock = clock
        self._events: dict[int, set[asyncio.Event]] = {}
        self._generations: dict[int, int] = {}
        self._feeds: dict[int, StateFeed] = {}

    def subscribe(self, execution_id: int) -> asyncio.Event:
        event = asyncio.Event()
        self._events.setdefault(execution_id, set()).add(event)
        return event

    def unsubscribe(self, execution_id: int, event: asyncio.Event) -> None:
        events = self._events.get(execution_id, set())
        events.discard(event)
        if not events:
            self._events.pop(execution_id, None)
            self._feeds.pop(execution_id, None)

    @property
    def streams(self) -> int:
        return sum(len(events) for events in self._events.values())

    def publish(self, execution_id: int) -> None:
        self._generations[execution_id] = self._generations.get(execution_id, 0) + 1
        for event in self._events.get(execution_id, set()):
            event.set()

    async def newer(
        self, execution_id: int, after_seq: int, read_after: Reader
    ) -> list[State] | None:
        """The states after `after_seq`, read at most once per publish or `poll_s` for all
        watchers; None when the feed no longer reaches back that far (read the history)."""
        feed = self._feeds.get(execution_id)
        if feed is None:
            feed = self._feeds[execution_id] = StateFeed(after_seq)
        if not feed.covers(after_seq):
            return None
        async with feed.lock:
            generation = self._generations.get(execution_id, 0)
            now = self._clock()
            if feed.read_generation != generation or now - feed.read_at >= self.poll_s:
                feed.read_generation, feed.read_at = generation, now
                feed.add(await read_after(feed.high))
        return feed.after(after_seq)
