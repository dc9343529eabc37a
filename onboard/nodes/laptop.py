"""The field laptop's view of a boat (`voyageur onboard laptop`): live states and what it
missed.

States arrive on the boat's state key. Zenoh reconnects on its own after a Wi-Fi drop or a
reboot of the boat, silently, so the monitor watches the sequence numbers instead: on opening,
and whenever a state arrives with a hole before it, a background thread asks the boat's
history for everything after the last unbroken state it holds. The laptop ends up with every
state the boat sent, in order, however the link came and went.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from onboard.comms.topics import TOPICS
from shared.messages import ExecutionState
from shared.zenoh_link import ZenohTls, zenoh_config

__all__ = ["Monitor"]


class Monitor:
    def __init__(
        self,
        boat: str,
        execution_id: int,
        connect: list[str],
        recheck_s: float = 2.0,
        tls: ZenohTls | None = None,
    ) -> None:
        self.boat, self.execution_id, self.connect = boat, execution_id, connect
        self.tls = tls
        self.recheck_s = recheck_s
        self.states: dict[int, ExecutionState] = {}
        self.lock = threading.Lock()
        self.session: Any = None
        self.subscriber: Any = None
        self._unbroken = 0  # every seq from 1 (an execution's first) up to this one is held
        self._wake = threading.Event()
        self._closing = threading.Event()
        self._worker: threading.Thread | None = None

    @property
    def last_seq(self) -> int:
        with self.lock:
            return max(self.states, default=-1)

    @property
    def has_gap(self) -> bool:
        with self.lock:
            return bool(self.states) and self._unbroken < max(self.states)

    def _keep(self, payload: bytes) -> int:
        state = ExecutionState.model_validate_json(payload)
        with self.lock:
            self.states.setdefault(state.seq, state)
            self._advance()
            gap = self._unbroken < state.seq
        if gap:
            self._wake.set()
        return state.seq

    def _advance(self) -> None:
        while self._unbroken + 1 in self.states:
            self._unbroken += 1

    def open(self) -> None:
        self.session = zenoh.open(zenoh_config([], self.connect, "peer", self.tls))
        key = TOPICS["state"].expr(self.boat, self.execution_id)
        self.subscriber = self.session.declare_subscriber(
            key, lambda s: self._keep(s.payload.to_bytes())
        )
        self.catch_up()
        self._closing.clear()
        self._worker = threading.Thread(target=self._fill_gaps, name="monitor-gaps", daemon=True)
        self._worker.start()

    def _fill_gaps(self) -> None:
        # Zenoh calls back on its own threads, where a query of our own must not wait.
        while not self._closing.is_set():
            self._wake.wait(self.recheck_s)
            self._wake.clear()
            if self._closing.is_set():
                return
            if self.has_gap:
                self.catch_up()

    def catch_up(self, after_seq: int | None = None, timeout_s: float = 5.0) -> int:
        """Ask the boat for every state after `after_seq` (default: the last of the unbroken
        run from seq 1); how many new states arrived."""
        key = TOPICS["history"].expr(self.boat, self.execution_id)
        with self.lock:
            after = self._unbroken if after_seq is None else after_seq
            before = len(self.states)
        try:
            replies = self.session.get(
                f"{key}?after_seq={after}",
                timeout=timeout_s,
                consolidation=zenoh.ConsolidationMode.NONE,
            )
            oldest = None
            for reply in replies:
                if reply.ok is not None:
                    seq = self._keep(reply.ok.payload.to_bytes())
                    oldest = seq if oldest is None else min(oldest, seq)
        except zenoh.ZError:
            return 0  # the session is closing; the next open catches up
        with self.lock:
            if oldest is not None and self._unbroken < oldest - 1:
                # The boat no longer keeps what came before `oldest`: that hole stays.
                self._unbroken = oldest - 1
                self._advance()
            return len(self.states) - before

    def close(self) -> None:
        self._closing.set()
        self._wake.set()
        if self._worker is not None:
            self._worker.join(timeout=10)
        if self.subscriber is not None:
            self.subscriber.undeclare()
        if self.session is not None:
            self.session.close()
        self.session = self.subscriber = self._worker = None

    def latest(self) -> ExecutionState | None:
        with self.lock:
            return self.states[max(self.states)] if self.states else None

    def follow(self, emit: Callable[[ExecutionState], None], poll_s: float = 0.2) -> None:
        """Emit every state in order as it arrives, until the execution is done."""
        emitted = -1
        while True:
            with self.lock:
                fresh = [(seq, self.states[seq]) for seq in sorted(self.states) if seq > emitted]
            for seq, state in fresh:
                emit(state)
                emitted = seq
            latest = self.latest()
            if latest is not None and latest.mode == "done":
                return
            time.sleep(poll_s)
