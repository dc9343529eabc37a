"""Wakes the live streams of an execution when one of its states arrives in this process."""

from __future__ import annotations

import asyncio

__all__ = ["LiveHub"]


class LiveHub:
    """One event per open stream, set when a state for its execution arrives."""

    def __init__(self) -> None:
        self._events: dict[int, set[asyncio.Event]] = {}

    def subscribe(self, execution_id: int) -> asyncio.Event:
        event = asyncio.Event()
        self._events.setdefault(execution_id, set()).add(event)
        return event

    def unsubscribe(self, execution_id: int, event: asyncio.Event) -> None:
        self._events.get(execution_id, set()).discard(event)

    @property
    def streams(self) -> int:
        return sum(len(events) for events in self._events.values())

    def publish(self, execution_id: int) -> None:
        for event in self._events.get(execution_id, set()):
            event.set()
