"""Secrets never reach a log: the access log shows paths without their query strings, and
query-string secrets in the server's other log lines are redacted.

Uvicorn logs each request's path with its query string (`GET /map/?token=...`, `"WebSocket
/v1/...?token=..." 403`); a link that carries a token would otherwise leave it in every log
that keeps those lines.
"""

from __future__ import annotations

import logging
import re

__all__ = ["PathsOnly", "RedactSecrets", "install_redaction", "redact"]

_SECRET = re.compile(r"(?i)\b(token|access_token|ticket|api_key|password)=[^&\s\"']+")
LOGGERS = ("uvicorn.access", "uvicorn.error", "uvicorn")


def redact(text: str) -> str:
    return _SECRET.sub(r"\1=[redacted]", text)


class RedactSecrets(logging.Filter):
    """Redacts secrets in a record's message and its arguments (uvicorn's access formatter
    reads the path from the arguments, so they keep their number and order)."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.msg, str):
            record.msg = redact(record.msg)
        if isinstance(record.args, tuple):
            record.args = tuple(redact(a) if isinstance(a, str) else a for a in record.args)
        return True


class PathsOnly(logging.Filter):
    """Uvicorn's access lines without query strings: `GET /v1/jobs?after=3` logs
    `GET /v1/jobs` (its arguments are client, method, path with query, version, status)."""

    def filter(self, record: logging.LogRecord) -> bool:
        args = record.args
        if isinstance(args, tuple) and len(args) == 5 and isinstance(args[2], str):
            record.args = (args[0], args[1], args[2].split("?", 1)[0], args[3], args[4])
        return True


def install_redaction() -> None:
    """Filter uvicorn's loggers (once; logging's configuration keeps logger filters)."""
    for name in LOGGERS:
        logger = logging.getLogger(name)
        if not any(isinstance(f, RedactSecrets) for f in logger.filters):
            logger.addFilter(RedactSecrets())
    access = logging.getLogger("uvicorn.access")
    if not any(isinstance(f, PathsOnly) for f in access.filters):
        access.addFilter(PathsOnly())
