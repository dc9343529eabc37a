"""The server as a Zenoh peer: boats' execution states published over Zenoh are stored and
streamed to map clients exactly as REST posts are.

Scouting by multicast is off; the endpoints are explicit (`VOYAGEUR_ZENOH_LISTEN`,
`VOYAGEUR_ZENOH_CONNECT`). The boat named in a key must be the execution's boat. Zenoh itself
authenticates nobody here: a deployment runs it with TLS and access control, which the
onboard runtime configures.
"""

from __future__ import annotations

import asyncio
import logging
import threading
from typing import Any

import zenoh
from pydantic import ValidationError
from sqlalchemy.orm import Session, sessionmaker

from server.errors import Forbidden, NotFound
from server.live.hub import LiveHub
from server.live.service import store_states
from server.settings import Settings
from shared.messages import (
    EXECUTION_HISTORY_KEY,
    EXECUTION_STATE_KEY,
    ExecutionState,
    OperatorCommand,
    command_key,
)
from shared.zenoh_link import ZenohTls, zenoh_config

__all__ = ["ZenohBridge"]

log = logging.getLogger(__name__)


class ZenohBridge:
    """Subscribes to every boat's execution state and stores what arrives; sends commands."""

    def __init__(
        self,
        settings: Settings,
        sessions: sessionmaker[Session],
        hub: LiveHub,
        loop: asyncio.AbstractEventLoop,
    ) -> None:
        self.sessions = sessions
        self.hub = hub
        self.loop = loop
        self.received = 0
        self.rejected = 0
        self.last_seq: dict[int, int] = {}  # per execution, the newest seq seen here
        self.session = zenoh.open(
            zenoh_config(
                settings.zenoh_listen,
                settings.zenoh_connect,
                settings.zenoh_mode,
                ZenohTls(settings.zenoh_tls_dir, "server") if settings.zenoh_tls_dir else None,
            )
        )
        self.subscriber = self.session.declare_subscriber(EXECUTION_STATE_KEY, self._on_sample)

    def _on_sample(self, sample: Any) -> None:
        key = str(sample.key_expr)
        parts = key.split("/")  # voyageur/boat/<boat>/execution/<id>/state
        try:
            boat, execution_id = parts[2], int(parts[4])
            state = ExecutionState.model_validate_json(sample.payload.to_bytes())
            result = store_states(self.sessions, execution_id, boat, [state])
        except (IndexError, ValueError, ValidationError, NotFound, Forbidden) as exc:
            # A malformed key or state, no such execution, or another boat's execution.
            self.rejected += 1
            log.warning("rejected a state on %s: %s", key, exc)
            return
        except Exception:  # the database, say: this state is lost here, the next ones are not
            self.rejected += 1
            log.exception("could not store a state on %s", key)
            return
        self.received += 1
        if result["stored"]:
            self.loop.call_soon_threadsafe(self.hub.publish, execution_id)
        previous = self.last_seq.get(execution_id)
        self.last_seq[execution_id] = max(state.seq, previous if previous is not None else -1)
        if previous is None or state.seq > previous + 1:
            # First word from this boat, or a gap: ask its history for what we missed.
            after = -1 if previous is None else previous
            threading.Thread(
                target=self._catch_up, args=(boat, execution_id, after), daemon=True
            ).start()

    def _catch_up(self, boat: str, execution_id: int, after_seq: int) -> None:
        key = EXECUTION_HISTORY_KEY.format(boat=boat, execution=execution_id)
        states = []
        try:
            for reply in self.session.get(
                f"{key}?after_seq={after_seq}",
                timeout=10.0,
                consolidation=zenoh.ConsolidationMode.NONE,
            ):
                if reply.ok is not None:
                    states.append(ExecutionState.model_validate_json(reply.ok.payload.to_bytes()))
            if states and store_states(self.sessions, execution_id, boat, states)["stored"]:
                self.loop.call_soon_threadsafe(self.hub.publish, execution_id)
        except Exception as exc:  # the boat went away again: the next gap asks again
            log.warning("history of %s/%s: %s", boat, execution_id, exc)

    def send_command(self, boat: str, command: OperatorCommand) -> None:
        """Publish an operator command on the boat's command key."""
        self.session.put(
            command_key(boat, command.execution_id), command.model_dump_json().encode()
        )

    def close(self) -> None:
        self.subscriber.undeclare()  # type: ignore[no-untyped-call]
        self.session.close()  # type: ignore[no-untyped-call]
