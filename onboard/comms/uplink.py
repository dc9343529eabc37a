"""States to the server over REST when the boat has no Zenoh link to it.

`send` never blocks the boat: states wait in memory and a background thread posts them in
batches; when the link is down they stay queued and go out, oldest first, once it is back
(the server ignores any it already has, so a resend is harmless).
"""

from __future__ import annotations

import threading
from collections import deque

import httpx

from shared.messages import ExecutionState

__all__ = ["RestUplink"]


class RestUplink:
    def __init__(
        self,
        server: str,
        token: str,
        execution_id: int,
        *,
        batch: int = 200,
        retry_s: float = 1.0,
        max_queued: int = 100_000,
    ) -> None:
        self.url = f"{server.rstrip('/')}/v1/executions/{execution_id}/states"
        self.headers = {"Authorization": f"Bearer {token}"}
        self.batch, self.retry_s = batch, retry_s
        self.queue: deque[ExecutionState] = deque(maxlen=max_queued)
        self.sent = 0
        self.failures = 0
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="rest-uplink", daemon=True)
        self._thread.start()

    @property
    def pending(self) -> int:
        return len(self.queue)

    def send(self, state: ExecutionState) -> None:
        self.queue.append(state)
        self._wake.set()

    def _run(self) -> None:
        with httpx.Client(timeout=5.0) as client:
            while not self._stop.is_set() or self.queue:
                self._wake.wait(self.retry_s)
                self._wake.clear()
                while self.queue:
                    chunk = [self.queue[i] for i in range(min(self.batch, len(self.queue)))]
                    body = {"states": [s.model_dump(mode="json") for s in chunk]}
                    try:
                        response = client.post(self.url, json=body, headers=self.headers)
                        response.raise_for_status()
                    except httpx.HTTPError:
                        self.failures += 1
                        if self._stop.wait(self.retry_s):
                            return  # closing with the link down: the saved state remains
                        break
                    for _ in chunk:
                        self.queue.popleft()
                    self.sent += len(chunk)

    def close(self, timeout_s: float = 5.0) -> None:
        """Flush what can be flushed within `timeout_s`, then stop."""
        self._wake.set()
        deadline = threading.Event()
        waited = 0.0
        while self.queue and waited < timeout_s:
            deadline.wait(0.1)
            waited += 0.1
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=timeout_s)
