"""Every topic to MCAP files, zstd-compressed and rotated; and replay of a log into the executor.

Each message is the JSON of its `shared.messages` schema, which is stored in the file as a
JSON Schema, so any MCAP tool (Foxglove, `mcap cat`) can read a log without Voyageur. Files
rotate by size and by duration; a file is complete (summary and index written) as soon as it
is rotated or closed. Chunks are closed and flushed to the file at least once a second, so a
kill -9 loses at most the last second; such a file has no summary, and `read_log` reads it
in order up to its last whole chunk and says how much it recovered.

Replay feeds the logged GPS fixes, operator commands and executor events (the local stack giving
up), at their logged times, into a fresh executor with the same policy: it must take the same
decisions, which makes a field log a regression test.
"""

from __future__ import annotations

import json
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from pydantic import BaseModel, ValidationError

from onboard.executor.arrival import Fix
from onboard.executor.core import Executor
from onboard.executor.mission import MissionMap
from shared.messages import (
    ExecutionPackage,
    ExecutionState,
    ExecutorEvent,
    ExecutorParameters,
    GpsFix,
    LogLine,
    OperatorCommand,
)

__all__ = ["LogRead", "Recorder", "read_log", "replay"]

SCHEMAS: dict[str, type[BaseModel]] = {
    "gps": GpsFix,
    "state": ExecutionState,
    "command": OperatorCommand,
    "event": ExecutorEvent,
    "log": LogLine,
}


class Recorder:
    def __init__(
        self,
        folder: str | Path,
        *,
        max_bytes: int = 64 * 1024 * 1024,
        max_seconds: float = 600.0,
        flush_every_s: float = 1.0,
        extra: dict[str, type[BaseModel]] | None = None,
    ) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.max_bytes, self.max_seconds = max_bytes, max_seconds
        self.flush_every_s = flush_every_s
        self._flushed = 0.0
        self.schemas = {**SCHEMAS, **(extra or {})}
        self.files: list[Path] = []
        self._file: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._channels: dict[str, int] = {}
        self._opened = 0.0
        self._sequence = 0
        self._last_time_s = 0.0
        self._lock = threading.Lock()  # the main loop, Zenoh's callbacks and log lines write

    def _open(self) -> Writer:
        name = f"mission-{time.strftime('%Y%m%d-%H%M%S')}-{len(self.files):03d}.mcap"
        path = self.folder / name
        self._file = open(path, "wb")  # noqa: SIM115 (closed on rotation)
        # Chunks are written when full: small enough that rotation by size sees them land.
        chunk = max(4096, min(1024 * 1024, self.max_bytes // 8))
        writer = Writer(self._file, chunk_size=chunk, compression=CompressionType.ZSTD)
        writer.start(profile="", library="voyageur")
        self._channels = {}
        for topic, schema in self.schemas.items():
            schema_id = writer.register_schema(
                name=schema.__name__,
                encoding="jsonschema",
                data=json.dumps(schema.model_json_schema()).encode(),
            )
            self._channels[topic] = writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_id
            )
        self.files.append(path)
        self._writer, self._opened = writer, time.monotonic()
        # The header and schemas at once: a file killed before its first chunk is still MCAP.
        writer.flush()  # type: ignore[no-untyped-call]
        self._flushed = self._opened
        return writer

    def write(self, topic: str, message: BaseModel, log_time_s: float) -> None:
        with self._lock:
            self._write(topic, message, log_time_s)

    def write_line(self, line: LogLine) -> None:
        """A log line on the `log` topic, at the time of the last message written (the
        boat's clock, which log records do not know)."""
        with self._lock:
            self._write("log", line, self._last_time_s)

    def _write(self, topic: str, message: BaseModel, log_time_s: float) -> None:
        self._last_time_s = max(self._last_time_s, log_time_s)
        writer = self._writer or self._open()
        assert self._file is not None
        if self._file.tell() > self.max_bytes or time.monotonic() - self._opened > self.max_seconds:
            self._close_file()
            writer = self._open()
        stamp = int(log_time_s * 1e9)
        self._sequence += 1
        writer.add_message(
            channel_id=self._channels[topic],
            log_time=stamp,
            publish_time=stamp,
            data=message.model_dump_json().encode(),
            sequence=self._sequence,
        )
        now = time.monotonic()
        if now - self._flushed >= self.flush_every_s:
            # Close the chunk: what a kill -9 can lose is under a second of log.
            writer.flush()  # type: ignore[no-untyped-call]
            self._flushed = now

    def _close_file(self) -> None:
        if self._writer is not None:
            self._writer.finish()  # type: ignore[no-untyped-call]
        if self._file is not None:
            self._file.close()
        self._writer, self._file = None, None

    def close(self) -> None:
        with self._lock:
            self._close_file()

    @property
    def bytes_written(self) -> int:
        return sum(p.stat().st_size for p in self.files if p.exists())


@dataclass
class LogRead:
    """What a log held: its messages in log-time order, and how each file ended."""

    messages: list[tuple[str, float, Any]] = field(default_factory=list)  # topic, s, message
    truncated: dict[str, int] = field(default_factory=dict)  # file -> messages recovered
    skipped: int = 0  # messages of a known topic that did not parse

    @property
    def notes(self) -> list[str]:
        return [
            f"{name} ends mid-record (the recorder was killed): recovered {count} messages "
            "up to its last whole chunk"
            for name, count in self.truncated.items()
        ] + ([f"{self.skipped} messages did not parse and were skipped"] if self.skipped else [])


def read_log(paths: list[Path]) -> LogRead:
    """Every message of the logs, in log-time order. Files are read in order, record by record,
    so one cut short by a crash gives what it holds up to its last whole chunk."""
    out = LogRead()
    for path in paths:
        channels: dict[int, Channel] = {}
        count = 0
        with open(path, "rb") as f:
            try:
                for record in StreamReader(f, record_size_limit=1 << 30).records:
                    if isinstance(record, Channel):
                        channels[record.id] = record
                    elif isinstance(record, Message) and record.channel_id in channels:
                        topic = channels[record.channel_id].topic
                        schema = SCHEMAS.get(topic)
                        if schema is None:
                            continue
                        try:
                            message = schema.model_validate_json(record.data)
                        except ValidationError:
                            out.skipped += 1
                            continue
                        out.messages.append((topic, record.log_time / 1e9, message))
                        count += 1
            except (McapError, struct.error, EOFError, ValueError):
                out.truncated[path.name] = count
    out.messages.sort(key=lambda m: m[1])
    return out


def replay(
    paths: list[Path], package: ExecutionPackage, config: ExecutorParameters | None = None
) -> dict[str, Any]:
    """Feed a log's fixes and commands to a fresh executor; compare with the logged states."""
    mission = MissionMap.from_package(package)
    executor = Executor(package.policy, mission, None, config or package.executor)
    logged: ExecutionState | None = None
    fixes = commands = 0
    log = read_log(paths)
    # Up to the last state logged: what a log cut short by a crash can be checked against.
    last_state = max((i for i, m in enumerate(log.messages) if m[0] == "state"), default=-1)
    for topic, _, message in log.messages[: last_state + 1]:
        if topic == "gps":
            fixes += 1
            fix = Fix(
                message.x_m,
                message.y_m,
                message.quality,
                message.hdop,
                message.heading_rad,
                message.speed_mps,
            )
            executor.update(fix, message.time_s)
        elif topic == "command":
            commands += 1
            executor.apply(message)
        elif topic == "event" and message.kind == "stuck":
            executor.local_stack_stuck()
        elif topic == "event" and message.kind in ("pilot", "autopilot_lost", "fence"):
            executor.memory.paused = True  # as the Atom paused it
        elif topic == "event" and message.kind == "battery":
            executor.battery_low("the log's battery failsafe")
        elif topic == "state":
            logged = message
    mem = executor.memory
    replayed = {
        "decision_path": mem.outcomes,
        "edge_states": mem.edge_states,
        "visited_targets": mem.visited,
        "mode": "paused" if mem.paused else mem.phase,
    }
    recorded = (
        {
            "decision_path": logged.decision_path,
            "edge_states": logged.edge_states,
            "visited_targets": logged.visited_targets,
            "mode": logged.mode,
        }
        if logged is not None
        else None
    )
    return {
        "fixes": fixes,
        "commands": commands,
        "replayed": replayed,
        "logged": recorded,
        "matches_log": recorded == replayed,
        "notes": log.notes,
    }
