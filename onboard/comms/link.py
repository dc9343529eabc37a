"""What an executor node says and hears over Zenoh, whatever drives the boat.

`BoatLink` publishes the execution state (and the global path) on the boat's keys, answers
history queries so that a laptop or server that lost the link catches up, and queues the
operator commands whose Ed25519 signature verifies against the pinned server key. The states
sent are appended to `history.jsonl` in the state folder, so a restarted boat still answers
for the states it sent before the restart; with a log folder every topic it handles is
recorded to MCAP; with a server URL the states also go over REST.

Nothing here needs the link to go on: a put on a session with no peer is dropped, not queued.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import queue
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh
from pydantic import BaseModel, ValidationError

from onboard.comms.recorder import Recorder
from onboard.comms.topics import TOPICS
from onboard.comms.uplink import RestUplink
from onboard.executor.arrival import Fix
from onboard.executor.core import Guidance
from shared.geo import LocalFrame
from shared.logs import LineHandler
from shared.messages import (
    EventKind,
    ExecutionState,
    ExecutorEvent,
    GlobalPath,
    GpsFix,
    OperatorCommand,
)
from shared.signing import CommandVerifier
from shared.zenoh_link import ZenohTls, zenoh_config

__all__ = ["BoatLink", "LinkOptions"]

log = logging.getLogger(__name__)
HISTORY = 20_000  # states kept for catch-up queries


@dataclass(frozen=True)
class LinkOptions:
    state_dir: Path
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    mode: str = "router"
    command_key: str | None = None
    server_url: str | None = None  # states also go here over REST (a boat token)
    token: str | None = None
    log_dir: Path | None = None  # MCAP logs of every topic
    max_command_age_s: float = 120.0  # a signed command older than this is a replay: refused
    tls_dir: Path | None = None  # the boat's keys (`voyageur onboard keys`): TLS and its ACL


def _loopback(endpoint: str) -> bool:
    """Does a Zenoh endpoint (tcp/HOST:PORT) listen on this computer only?"""
    host = endpoint.partition("/")[2].rpartition(":")[0].strip("[]")
    return host in ("localhost", "::1") or host.startswith("127.")


class BoatLink:
    def __init__(
        self,
        boat: str,
        execution_id: int,
        options: LinkOptions,
        *,
        resumed: bool,
        record: dict[str, type[BaseModel]] | None = None,
    ) -> None:
        self.boat, self.execution_id = boat, execution_id
        options.state_dir.mkdir(parents=True, exist_ok=True)
        self.verifier = CommandVerifier(options.command_key) if options.command_key else None
        self.max_command_age_s = options.max_command_age_s
        self.commands: queue.Queue[OperatorCommand] = queue.Queue()
        self.rejected = 0
        self.history_file = options.state_dir / "history.jsonl"
        self.history = self._load_history() if resumed else OrderedDict()
        self._history_out = open(self.history_file, "ab" if self.history else "wb")  # noqa: SIM115
        if self.history:
            self._history_out.write(b"\n")  # ends a line a kill -9 may have torn
        self.session = zenoh.open(
            zenoh_config(
                list(options.listen),
                list(options.connect),
                options.mode,
                ZenohTls(options.tls_dir, "atom") if options.tls_dir is not None else None,
            )
        )
        if options.tls_dir is None:
            open_to = [e for e in options.listen if not _loopback(e)]
            if open_to:
                log.warning(
                    "listening on %s without the boat's keys: anything on that network can "
                    "publish thrust and perception; give --tls-dir (voyageur onboard keys)",
                    ", ".join(open_to),
                )
        self.keys = {name: t.expr(boat, execution_id) for name, t in TOPICS.items()}
        self.state_pub = self.session.declare_publisher(self.keys["state"])
        self.path_pub = self.session.declare_publisher(self.keys["global_path"])
        self.command_sub = self.session.declare_subscriber(self.keys["command"], self._on_command)
        self.history_q = self.session.declare_queryable(self.keys["history"], self._on_history)
        self._entities: list[Any] = [
            self.history_q,
            self.command_sub,
            self.path_pub,
            self.state_pub,
        ]
        self.recorder = (
            Recorder(options.log_dir, extra=record) if options.log_dir is not None else None
        )
        self._log_lines = LineHandler(self.recorder.write_line) if self.recorder else None
        if self._log_lines is not None:
            logging.getLogger().addHandler(self._log_lines)  # the log, beside what it explains
        self.uplink = (
            RestUplink(
                options.server_url,
                options.token or "",
                execution_id,
                on_command=self.accept_command,
            )
            if options.server_url
            else None
        )

    def _load_history(self) -> OrderedDict[int, bytes]:
        """The states sent before a restart (a torn last line from a kill -9 is skipped)."""
        history: OrderedDict[int, bytes] = OrderedDict()
        if not self.history_file.exists():
            return history
        with open(self.history_file, "rb") as f:
            for line in f:
                try:
                    seq = int(json.loads(line)["seq"])
                except (ValueError, KeyError, TypeError):
                    continue
                history[seq] = line.rstrip(b"\n")
                while len(history) > HISTORY:
                    history.popitem(last=False)
        return history

    def channel(self, topic: str, capacity: int) -> Any:
        """A subscriber to one of the boat's own topics (the Jetson's perception, say) that
        keeps the latest `capacity` samples for the caller's loop to drain with `try_recv()`:
        no Python runs on Zenoh's threads for a stream at sensor rates."""
        ring: Any = zenoh.handlers.RingChannel(capacity)
        sub = self.session.declare_subscriber(self.keys[topic], ring)
        self._entities.insert(0, sub)
        return sub

    def publisher(self, topic: str) -> Any:
        pub = self.session.declare_publisher(self.keys[topic])
        self._entities.insert(0, pub)
        return pub

    # Zenoh callbacks (other threads): parse, check, hand over.

    def _on_command(self, sample: Any) -> None:
        try:
            command = OperatorCommand.model_validate_json(sample.payload.to_bytes())
        except ValidationError as exc:
            self.rejected += 1
            log.warning("dropped a malformed command: %s", exc)
            return
        self.accept_command(command)

    def accept_command(self, command: OperatorCommand) -> None:
        """A command from Zenoh or the REST uplink: kept for the control loop if it is signed
        by the server's key, for this execution, and fresh; counted as rejected if not."""
        if self.verifier is None or not self.verifier.verify(command):
            self.rejected += 1
            log.warning("dropped command %s: its signature does not verify", command.id)
            return
        if command.execution_id != self.execution_id:
            self.rejected += 1
            return
        issued = command.issued_at
        if issued.tzinfo is None:
            issued = issued.replace(tzinfo=dt.UTC)
        age_s = (dt.datetime.now(dt.UTC) - issued).total_seconds()
        if abs(age_s) > self.max_command_age_s:
            # Signed, but stale (a recording played back) or from a clock far off: refused.
            self.rejected += 1
            log.warning("dropped command %s: issued %.0f s from now", command.id, -age_s)
            return
        self.commands.put(command)

    def _on_history(self, query: Any) -> None:
        after = int(query.parameters.get("after_seq") or -1)
        for seq, payload in list(self.history.items()):
            if seq > after:
                query.reply(str(query.key_expr), payload)

    # Out

    def pending_commands(self, t: float) -> list[OperatorCommand]:
        """The verified commands that arrived since the last call (recorded at `t`)."""
        out = []
        while not self.commands.empty():
            command = self.commands.get()
            if self.recorder is not None:
                self.recorder.write("command", command, t)
            out.append(command)
        return out

    def record_fix(self, fix: Fix, t: float) -> None:
        if self.recorder is None:
            return
        message = GpsFix(
            time_s=t,
            x_m=fix.x,
            y_m=fix.y,
            quality=fix.quality,
            hdop=fix.hdop,
            heading_rad=fix.heading_rad,
            speed_mps=fix.speed_mps,
        )
        self.recorder.write("gps", message, t)

    def record_event(
        self,
        kind: EventKind,
        t: float,
        detail: str = "",
    ) -> None:
        if self.recorder is not None:
            event = ExecutorEvent(time_s=t, kind=kind, detail=detail)
            self.recorder.write("event", event, t)

    def publish(
        self, state: ExecutionState, guidance: Guidance, frame: LocalFrame | None, t: float
    ) -> None:
        payload = state.model_dump_json().encode()
        self.history[state.seq] = payload
        while len(self.history) > HISTORY:
            self.history.popitem(last=False)
        self._history_out.write(payload + b"\n")
        self._history_out.flush()
        self.state_pub.put(payload)
        if self.recorder is not None:
            self.recorder.write("state", state, t)
        if self.uplink is not None:
            self.uplink.send(state)
        points = [frame.to_lonlat(*p) for p in guidance.path] if frame is not None else []
        path = GlobalPath(mode=guidance.mode, points_lonlat=points, speed_mps=guidance.speed_mps)
        self.path_pub.put(path.model_dump_json().encode())

    def close(self) -> None:
        if self.uplink is not None:
            self.uplink.close()
        if self._log_lines is not None:
            logging.getLogger().removeHandler(self._log_lines)
        if self.recorder is not None:
            self.recorder.close()
        for entity in self._entities:
            entity.undeclare()
        self.session.close()  # type: ignore[no-untyped-call]
        self._history_out.close()
