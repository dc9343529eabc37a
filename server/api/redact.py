"""Secrets never reach a log: query-string tokens in the server's log lines are redacted.

Uvicorn logs each request's path with its query string (`GET /map/?token=...`, `"WebSocket
/v1/...?token=..." 403`); a link that carries a token would otherwise leave it in every log
that keeps those lines.
"""

from __future__ import annotations

import logging
import re

__all__ = ["RedactSecrets", "install_redaction", "redact"]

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


def install_redaction() -> None:
    """Filter uvicorn's loggers (once; logging's configuration keeps logger filters)."""
    for name in LOGGERS:
        logger = logging.getLogger(name)
        if not any(isinstance(f, RedactSecrets) for f in logger.filters):
            logger.addFilter(RedactSecrets())
