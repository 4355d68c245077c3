"""Database engines and programmatic Alembic migrations (SQLite and PostgreSQL)."""

from __future__ import annotations

import fcntl
import logging
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from alembic import command
from alembic.config import Config
from sqlalchemy import Connection, Engine, create_engine, event, text

log = logging.getLogger(__name__)

MIGRATIONS_DIR = Path(__file__).with_name("migrations")
#: arbitrary constant key of the PostgreSQL advisory lock serialising migrations
_PG_MIGRATION_LOCK = 7_212_002_001
SQLITE_BUSY_TIMEOUT_MS = 30_000


@contextmanager
def connected(engine: Engine, connection: Connection | None = None) -> Iterator[Connection]:
    """``connection`` if the caller has one (several reads of one request share it: one
    pool checkout, one ping), else a new one, closed afterwards."""
    if connection is not None:
        yield connection
        return
    with engine.connect() as own:
        yield own


class NulInText(ValueError):
    """A text bound for the database holds a NUL character (PostgreSQL cannot store one)."""


def make_engine(url: str) -> Engine:
    """An engine for ``url``; SQLite gets WAL, a busy timeout and foreign keys.

    Both refuse a statement whose text parameters hold a NUL (:class:`NulInText`,
    before anything is sent), so a NUL from a query string or a form field is the
    same refusal on either backend, not a ``DataError`` on PostgreSQL only.
    """
    if url.startswith("sqlite"):
        _ensure_sqlite_parent(url)
        engine = create_engine(
            url, connect_args={"timeout": SQLITE_BUSY_TIMEOUT_MS / 1000, "check_same_thread": False}
        )
        event.listen(engine, "connect", _sqlite_pragmas)
    else:
        if url.startswith("postgresql://"):
            url = "postgresql+psycopg://" + url.removeprefix("postgresql://")
        engine = create_engine(url, pool_pre_ping=True, pool_size=5, max_overflow=5)
    event.listen(engine, "before_cursor_execute", _refuse_nul)
    return engine


def _refuse_nul(_conn: Any, _cursor: Any, _statement: str, parameters: Any, _context: Any,
                executemany: bool) -> None:
    for row in (parameters if executemany else (parameters,)):
        values = row.values() if isinstance(row, dict) else (row or ())
        for value in values:
            if isinstance(value, str) and "\0" in value:
                raise NulInText("text must not contain NUL characters")


def _ensure_sqlite_parent(url: str) -> None:
    path = url.split(":///", 1)[-1]
    if path and path != ":memory:":
        Path(path).parent.mkdir(parents=True, exist_ok=True)


def _sqlite_pragmas(dbapi_connection: Any, _record: Any) -> None:
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
    cursor.execute("PRAGMA foreign_keys=ON")
    cursor.execute("PRAGMA synchronous=NORMAL")
    cursor.close()


def alembic_config(url: str) -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    config.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return config


def migrate(engine: Engine, *, lock_dir: Path | None = None) -> None:
    """Upgrade the schema to head; safe when API and workers start at once.

    PostgreSQL serialises concurrent callers with an advisory lock; SQLite with
    a file lock next to the database (``lock_dir``).
    """
    config = alembic_config(str(engine.url))
    if engine.dialect.name == "postgresql":
        with engine.connect() as connection:
            connection.execute(text("SELECT pg_advisory_lock(:k)"), {"k": _PG_MIGRATION_LOCK})
            connection.commit()
            try:
                _upgrade(config, connection)
            finally:
                connection.execute(text("SELECT pg_advisory_unlock(:k)"), {"k": _PG_MIGRATION_LOCK})
                connection.commit()
        return
    lock_path = (lock_dir or Path(".")) / ".migrate.lock"
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    with open(lock_path, "w") as lock_file:
        fcntl.flock(lock_file, fcntl.LOCK_EX)
        try:
            with engine.connect() as connection:
                _upgrade(config, connection)
        finally:
            fcntl.flock(lock_file, fcntl.LOCK_UN)


def _upgrade(config: Config, connection: Any) -> None:
    config.attributes["connection"] = connection
    command.upgrade(config, "head")
    connection.commit()
    log.info("database schema at head", extra={"url": connection.engine.url.render_as_string()})
