"""States to the server and operator commands from it over REST, when the boat has no
Zenoh link to the server.

`send` never blocks the boat: states wait in memory and a background thread posts them in
batches; when the link is down they stay queued and go out, oldest first, once it is back
(the server ignores any it already has, so a resend is harmless).

With `on_command`, a second thread asks the server every `command_poll_s` for the commands
after the last it got (`GET .../commands?after_id=N`) and hands each to `on_command`, which
verifies it as a command that came over Zenoh is verified. A boat reaching the server only
over REST once answered "sent" to an emergency stop and sailed on: nothing fetched it.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable

import httpx
from pydantic import ValidationError

from shared.messages import ExecutionState, OperatorCommand

__all__ = ["RestUplink"]

log = logging.getLogger(__name__)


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
        on_command: Callable[[OperatorCommand], None] | None = None,
        command_poll_s: float = 1.0,
    ) -> None:
        base = f"{server.rstrip('/')}/v1/executions/{execution_id}"
        self.url = f"{base}/states"
        self.commands_url = f"{base}/commands"
        self.headers = {"Authorization": f"Bearer {token}"}
        self.on_command, self.command_poll_s = on_command, command_poll_s
        self.last_command_id = 0
        self.commands_fetched = 0
        self.command_polls = 0  # answered asks for commands
        self.batch, self.retry_s = batch, retry_s
        self.queue: deque[ExecutionState] = deque(maxlen=max_queued)
        self.sent = 0
        self.failures = 0
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="rest-uplink", daemon=True)
        self._thread.start()
        self._commands = None
        if on_command is not None:
            self._commands = threading.Thread(
                target=self._fetch_commands, name="rest-commands", daemon=True
            )
            self._commands.start()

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

    def _fetch_commands(self) -> None:
        """The commands after the last one fetched, every `command_poll_s`, oldest first."""
        assert self.on_command is not None
        with httpx.Client(timeout=5.0) as client:
            while not self._stop.wait(self.command_poll_s):
                try:
                    response = client.get(
                        self.commands_url,
                        params={"after_id": self.last_command_id},
                        headers=self.headers,
                    )
                    response.raise_for_status()
                    listed = response.json()
                except (httpx.HTTPError, ValueError):
                    continue  # the link is down: asked again at the next poll
                self.command_polls += 1
                for item in listed:
                    try:
                        command = OperatorCommand.model_validate(item)
                    except ValidationError as exc:
                        log.warning("dropped a malformed command from the server: %s", exc)
                        continue
                    self.last_command_id = max(self.last_command_id, command.id)
                    self.commands_fetched += 1
                    self.on_command(command)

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
        if self._commands is not None:
            self._commands.join(timeout=timeout_s)
