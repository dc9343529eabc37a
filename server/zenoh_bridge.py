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
from typing import Any

import zenoh
from pydantic import ValidationError
from sqlalchemy.orm import Session, sessionmaker

from server.api.routes.live import LiveHub, store_states
from server.settings import Settings
from shared.messages import (
    EXECUTION_STATE_KEY,
    ExecutionState,
    OperatorCommand,
    command_key,
)
from shared.zenoh_link import zenoh_config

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
        self.session = zenoh.open(
            zenoh_config(settings.zenoh_listen, settings.zenoh_connect, settings.zenoh_mode)
        )
        self.subscriber = self.session.declare_subscriber(EXECUTION_STATE_KEY, self._on_sample)

    def _on_sample(self, sample: Any) -> None:
        key = str(sample.key_expr)
        parts = key.split("/")  # voyageur/boat/<boat>/execution/<id>/state
        try:
            boat, execution_id = parts[2], int(parts[4])
            state = ExecutionState.model_validate_json(sample.payload.to_bytes())
            result = store_states(self.sessions, execution_id, boat, [state])
        except (IndexError, ValueError, ValidationError) as exc:
            self.rejected += 1
            log.warning("rejected a state on %s: %s", key, exc)
            return
        except Exception as exc:  # e.g. the execution does not exist, or another boat's
            self.rejected += 1
            log.warning("rejected a state on %s: %s", key, getattr(exc, "detail", exc))
            return
        self.received += 1
        if result["stored"]:
            self.loop.call_soon_threadsafe(self.hub.publish, execution_id)

    def send_command(self, boat: str, command: OperatorCommand) -> None:
        """Publish an operator command on the boat's command key."""
        self.session.put(
            command_key(boat, command.execution_id), command.model_dump_json().encode()
        )

    def close(self) -> None:
        self.subscriber.undeclare()  # type: ignore[no-untyped-call]
        self.session.close()  # type: ignore[no-untyped-call]
