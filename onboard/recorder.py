"""Every topic to MCAP files, zstd-compressed and rotated; and replay of a log into the executor.

Each message is the JSON of its `shared.messages` schema, which is stored in the file as a
JSON Schema, so any MCAP tool (Foxglove, `mcap cat`) can read a log without Voyageur. Files
rotate by size and by duration; a file is complete (summary and index written) as soon as it
is rotated or closed, and a crash loses at most the chunk being filled.

Replay feeds the logged GPS fixes and operator commands, at their logged times, into a fresh
executor with the same policy: it must take the same decisions, which makes a field log a
regression test.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import IO, Any

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from pydantic import BaseModel

from onboard.executor.arrival import Fix
from onboard.executor.core import Executor, ExecutorConfig
from onboard.executor.mission import MissionMap
from shared.messages import ExecutionState, GpsFix, OperatorCommand

__all__ = ["Recorder", "replay"]

SCHEMAS: dict[str, type[BaseModel]] = {
    "gps": GpsFix,
    "state": ExecutionState,
    "command": OperatorCommand,
}


class Recorder:
    def __init__(
        self,
        folder: str | Path,
        *,
        max_bytes: int = 64 * 1024 * 1024,
        max_seconds: float = 600.0,
        extra: dict[str, type[BaseModel]] | None = None,
    ) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.max_bytes, self.max_seconds = max_bytes, max_seconds
        self.schemas = {**SCHEMAS, **(extra or {})}
        self.files: list[Path] = []
        self._file: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._channels: dict[str, int] = {}
        self._opened = 0.0
        self._sequence = 0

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
        return writer

    def write(self, topic: str, message: BaseModel, log_time_s: float) -> None:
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

    def _close_file(self) -> None:
        if self._writer is not None:
            self._writer.finish()  # type: ignore[no-untyped-call]
        if self._file is not None:
            self._file.close()
        self._writer, self._file = None, None

    def close(self) -> None:
        self._close_file()

    @property
    def bytes_written(self) -> int:
        return sum(p.stat().st_size for p in self.files if p.exists())


def read_log(paths: list[Path]) -> list[tuple[str, float, Any]]:
    """(topic, log time in seconds, message) of every message, in log-time order."""
    out: list[tuple[str, float, Any]] = []
    for path in paths:
        with open(path, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
                schema = SCHEMAS.get(channel.topic)
                if schema is None:
                    continue
                out.append(
                    (
                        channel.topic,
                        message.log_time / 1e9,
                        schema.model_validate_json(message.data),
                    )
                )
    out.sort(key=lambda m: m[1])
    return out


def replay(
    paths: list[Path], package: dict[str, Any], config: ExecutorConfig | None = None
) -> dict[str, Any]:
    """Feed a log's fixes and commands to a fresh executor; compare with the logged states."""
    mission = MissionMap.build(package["instance"], package.get("graph"))
    executor = Executor(package["policy"], mission, None, config)
    logged: ExecutionState | None = None
    fixes = commands = 0
    for topic, _, message in read_log(paths):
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
    }
