"""Structured logging: one JSON object per line, carrying ``job_id`` and ``stage``."""

from __future__ import annotations

import json
import logging
import sys
from datetime import UTC, datetime
from typing import Any

_CONTEXT_KEYS = ("job_id", "stage", "task_id", "attempt", "code")


class JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        entry: dict[str, Any] = {
            "ts": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds"),
            "level": record.levelname,
            "logger": record.name,
            "msg": record.getMessage(),
        }
        for key in _CONTEXT_KEYS:
            value = getattr(record, key, None)
            if value is not None:
                entry[key] = value
        if record.exc_info:
            entry["traceback"] = self.formatException(record.exc_info)
        return json.dumps(entry, default=str)


def configure_logging(level: str = "INFO") -> None:
    """Route the root logger to stderr as JSON lines (idempotent)."""
    root = logging.getLogger()
    root.setLevel(level)
    for handler in root.handlers:
        if getattr(handler, "_to2cad", False):
            return
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(JsonFormatter())
    handler._to2cad = True  # type: ignore[attr-defined]
    root.addHandler(handler)


class _ContextAdapter(logging.LoggerAdapter[logging.Logger]):
    """Merges the adapter's context with a call's own ``extra`` (the stdlib replaces it)."""

    def process(self, msg: Any, kwargs: Any) -> tuple[Any, Any]:
        kwargs["extra"] = {**(self.extra or {}), **kwargs.get("extra", {})}
        return msg, kwargs


def job_logger(name: str, job_id: str, **context: Any) -> logging.LoggerAdapter[logging.Logger]:
    """A logger whose records carry ``job_id`` (and any further context)."""
    return _ContextAdapter(logging.getLogger(name), {"job_id": job_id, **context})
