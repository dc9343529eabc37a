"""The field laptop's view of a boat (`--role laptop`): live states, and the history it missed.

States arrive on the boat's state key; whenever the monitor (re)connects it asks the boat's
history for every state after the last one it holds, so a Wi-Fi drop leaves no gap.
"""

from __future__ import annotations

import threading
from typing import Any

import zenoh

from onboard.topics import TOPICS
from shared.messages import ExecutionState
from shared.zenoh_link import zenoh_config

__all__ = ["Monitor"]


class Monitor:
    def __init__(self, boat: str, execution_id: int, connect: list[str]) -> None:
        self.boat, self.execution_id, self.connect = boat, execution_id, connect
        self.states: dict[int, ExecutionState] = {}
        self.lock = threading.Lock()
        self.session: Any = None
        self.subscriber: Any = None

    @property
    def last_seq(self) -> int:
        with self.lock:
            return max(self.states, default=-1)

    def _keep(self, payload: bytes) -> None:
        state = ExecutionState.model_validate_json(payload)
        with self.lock:
            self.states.setdefault(state.seq, state)

    def open(self) -> None:
        self.session = zenoh.open(zenoh_config([], self.connect, "peer"))
        key = TOPICS["state"].expr(self.boat, self.execution_id)
        self.subscriber = self.session.declare_subscriber(
            key, lambda s: self._keep(s.payload.to_bytes())
        )
        self.catch_up()

    def catch_up(self, timeout_s: float = 5.0) -> int:
        """Ask the boat for what came after the last state held; how many arrived."""
        key = TOPICS["history"].expr(self.boat, self.execution_id)
        before = len(self.states)
        replies = self.session.get(
            f"{key}?after_seq={self.last_seq}",
            timeout=timeout_s,
            consolidation=zenoh.ConsolidationMode.NONE,
        )
        for reply in replies:
            if reply.ok is not None:
                self._keep(reply.ok.payload.to_bytes())
        return len(self.states) - before

    def close(self) -> None:
        if self.subscriber is not None:
            self.subscriber.undeclare()
        if self.session is not None:
            self.session.close()
        self.session = self.subscriber = None

    def latest(self) -> ExecutionState | None:
        with self.lock:
            return self.states[max(self.states)] if self.states else None
