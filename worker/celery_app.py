"""The Celery application of the worker, configured from ``jobs.settings``.

Run it with ``to2cad worker`` (or ``celery -A worker.celery_app worker``); the
schema migrations are applied when the worker's main process starts, which also
supervises its pool processes (``worker.supervision``: stage budgets, hard stops).
"""

from __future__ import annotations

from typing import Any

from celery.signals import worker_init

from jobs.db import make_engine, migrate
from jobs.ledger import Ledger
from jobs.logs import configure_logging
from jobs.queue import make_celery
from jobs.settings import get_settings
from worker.supervision import supervision_step

settings = get_settings()
app = make_celery(settings, include=["worker.tasks", "worker.webhooks"])


@worker_init.connect
def _migrate_on_start(**_: Any) -> None:
    configure_logging(settings.log_level)
    settings.ensure_directories()
    migrate(make_engine(settings.effective_database_url), lock_dir=settings.data_dir)


def _ledger() -> Ledger:
    return Ledger(make_engine(settings.effective_database_url))


app.steps["worker"].add(supervision_step(settings, _ledger))
