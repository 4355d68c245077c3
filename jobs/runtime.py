"""The process-wide service objects (settings, ledger, storage), built once at start-up."""

from __future__ import annotations

from dataclasses import dataclass

from jobs.db import make_engine, migrate
from jobs.ledger import Ledger
from jobs.settings import Settings
from jobs.storage import Storage, open_storage


@dataclass(frozen=True)
class Runtime:
    settings: Settings
    ledger: Ledger
    storage: Storage


def open_runtime(settings: Settings, *, apply_migrations: bool = True) -> Runtime:
    """Create the data folders, connect the ledger (migrating it to head) and storage."""
    settings.ensure_directories()
    engine = make_engine(settings.effective_database_url)
    if apply_migrations:
        migrate(engine, lock_dir=settings.data_dir)
    return Runtime(settings, Ledger(engine), open_storage(settings))
