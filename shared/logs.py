"""One logging configuration for every Voyageur process.

`configure(level)` sends log records to stderr: one readable line each at a terminal, or one
JSON object each (`LogLine`) on the boat, where a field log is read by tools. A process that
records MCAP also hands each record to its recorder (`LineHandler`), which stores it on the
`log` topic beside the messages it explains.
"""

from __future__ import annotations

import datetime as dt
import logging
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Literal

if TYPE_CHECKING:
    from shared.messages import LogLine

__all__ = ["LEVELS", "JsonLines", "LineHandler", "configure", "log_line"]

LEVELS = ("debug", "info", "warning", "error")
Level = Literal["DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL"]
_NAMES: tuple[Level, ...] = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")
_HANDLER = "voyageur-stderr"
CHATTY = ("alembic", "httpx", "httpcore", "matplotlib", "urllib3")


def log_line(record: logging.LogRecord) -> LogLine:
    """A log record as the message that carries it."""
    from shared.messages import LogLine  # here: the command line's start-up stays light

    error = None
    if record.exc_info:
        error = logging.Formatter().formatException(record.exc_info)
    level = record.levelname if record.levelname in _NAMES else "INFO"
    return LogLine(
        time=dt.datetime.fromtimestamp(record.created, dt.UTC).isoformat(timespec="milliseconds"),
        level=level,
        logger=record.name,
        message=record.getMessage(),
        error=error,
    )


class JsonLines(logging.Formatter):
    """Each record as one line of JSON, a `LogLine`."""

    def format(self, record: logging.LogRecord) -> str:
        return log_line(record).model_dump_json(exclude_none=True)


class LineHandler(logging.Handler):
    """Hands each record, as a `LogLine`, to `sink` (a recorder's writer); a failing sink
    never breaks the code that logged."""

    def __init__(self, sink: Callable[[LogLine], None], level: int = logging.INFO) -> None:
        super().__init__(level)
        self.sink = sink

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.sink(log_line(record))
        except Exception:
            self.handleError(record)


class _Stderr(logging.StreamHandler):  # type: ignore[type-arg]
    """A stream handler on whatever `sys.stderr` is when it writes (tests capture it)."""

    @property
    def stream(self) -> Any:
        return sys.stderr

    @stream.setter
    def stream(self, _: Any) -> None:
        pass


def configure(level: str = "info", *, json_lines: bool = False) -> None:
    """Log at `level` and above to stderr, readable or as JSON lines; again replaces it."""
    if level.lower() not in LEVELS:
        raise ValueError(f"log level {level!r}: choose one of {', '.join(LEVELS)}")
    root = logging.getLogger()
    for handler in [h for h in root.handlers if h.get_name() == _HANDLER]:
        root.removeHandler(handler)
    handler = _Stderr()
    handler.set_name(_HANDLER)
    handler.setFormatter(
        JsonLines()
        if json_lines
        else logging.Formatter("%(asctime)s %(levelname)-7s %(name)s: %(message)s", "%H:%M:%S")
    )
    root.addHandler(handler)
    root.setLevel(level.upper())
    # Libraries that narrate every request or migration step speak only of trouble, unless
    # debugging.
    for name in CHATTY:
        logging.getLogger(name).setLevel(logging.NOTSET if level == "debug" else logging.WARNING)
