"""Admission control: the API does a bounded amount of work at once, and shares it fairly.

Under a crowd a server that takes every request at once runs out of something: worker
threads, or database connections held by requests that wait for a thread to finish them
(with 200 clients the pool's 30 s timeout was all anyone got). Here at most `limit` HTTP
requests run at once, which the database pool is sized to hold (`server.db.engine`); the
rest wait in one queue per route family (`/v1/executions`, `/v1/areas`, ...), served in
turn, so a crowd on one family delays another by at most a request or two. A request that
cannot start within `max_wait_s`, or finds `max_waiting` ahead of it, gets a quick 503 with
`Retry-After` instead of a long silence.

The web map's files, `/healthz` and WebSockets are not counted: they hold no database
connection across their life (a stream takes one per read, through `DatabaseGate`).
"""

from __future__ import annotations

import asyncio
import math
from collections import deque
from collections.abc import Callable
from typing import Any, TypeVar

from fastapi.concurrency import run_in_threadpool
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Receive, Scope, Send

__all__ = ["Admission", "AdmissionControl", "DatabaseGate", "Overloaded"]

T = TypeVar("T")


class Overloaded(Exception):
    """No room to start this request soon enough."""


class Admission:
    """A counting semaphore whose waiters queue per family and are served round-robin."""

    def __init__(self, limit: int, max_waiting: int, max_wait_s: float) -> None:
        self.limit, self.max_waiting, self.max_wait_s = limit, max_waiting, max_wait_s
        self._free = limit
        self._queues: dict[str, deque[asyncio.Future[None]]] = {}
        self._turns: deque[str] = deque()  # families with waiters, next first
        self.refused = 0

    @property
    def running(self) -> int:
        return self.limit - self._free

    @property
    def waiting(self) -> int:
        return sum(len(q) for q in self._queues.values())

    async def acquire(self, family: str) -> None:
        """Wait for a slot; `Overloaded` when the queue is full or the wait too long."""
        if self._free > 0 and not self._turns:
            self._free -= 1
            return
        if self.waiting >= self.max_waiting:
            self.refused += 1
            raise Overloaded(f"{self.waiting} requests are waiting already")
        granted: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        queue = self._queues.setdefault(family, deque())
        queue.append(granted)
        if len(queue) == 1:
            self._turns.append(family)
        try:
            await asyncio.wait_for(asyncio.shield(granted), self.max_wait_s)
        except (TimeoutError, asyncio.CancelledError) as exc:
            if granted.done() and not granted.cancelled():
                self.release()  # granted as we gave up: hand the slot on
            else:
                granted.cancel()
                self._forget(family, granted)
            if isinstance(exc, TimeoutError):
                self.refused += 1
                raise Overloaded(f"no room within {self.max_wait_s:g} s") from None
            raise

    def _forget(self, family: str, granted: asyncio.Future[None]) -> None:
        queue = self._queues.get(family)
        if queue is None:
            return
        try:
            queue.remove(granted)
        except ValueError:
            return
        if not queue:
            del self._queues[family]
            self._turns.remove(family)

    def release(self) -> None:
        """Hand the slot to the next family's oldest waiter, or free it."""
        while self._turns:
            family = self._turns.popleft()
            queue = self._queues[family]
            granted = queue.popleft()
            if queue:
                self._turns.append(family)
            else:
                del self._queues[family]
            if not granted.done():
                granted.set_result(None)
                return
        self._free += 1


def family_of(path: str) -> str:
    """The queue a path waits in: its first two segments (`/v1/executions`)."""
    return "/".join(path.split("/", 3)[:3])


class AdmissionControl:
    """ASGI middleware: every `/v1` HTTP request passes through an `Admission`."""

    def __init__(self, app: ASGIApp, admission: Admission) -> None:
        self.app = app
        self.admission = admission

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path: str = scope.get("path", "")
        if scope["type"] != "http" or not path.startswith("/v1/"):
            await self.app(scope, receive, send)
            return
        try:
            await self.admission.acquire(family_of(path))
        except Overloaded as exc:
            retry_s = max(1, math.ceil(self.admission.max_wait_s))
            refusal = JSONResponse(
                {"detail": f"the server is busy ({exc}); retry in {retry_s} s"},
                status_code=503,
                headers={"Retry-After": str(retry_s)},
            )
            await refusal(scope, receive, send)
            return
        try:
            await self.app(scope, receive, send)
        finally:
            self.admission.release()


class DatabaseGate:
    """Database work of long-lived connections (WebSocket streams, their token checks) runs
    through here: at most `slots` at once, so a few hundred watchers cannot take the pool."""

    def __init__(self, slots: int) -> None:
        self.slots = slots
        self._semaphore = asyncio.Semaphore(slots)

    async def run(self, fn: Callable[..., T], *args: Any) -> T:
        async with self._semaphore:
            return await run_in_threadpool(fn, *args)
