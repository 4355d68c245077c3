"""The Celery application configuration shared by producer (API) and consumer (worker).

``make_celery`` builds an app without any task code: the API uses it to
``send_task`` by name and to broadcast ``revoke``; the worker adds its task
module on top. There is no eager mode and no result backend: the job ledger is
the only source of truth about a job.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

from celery import Celery
from kombu import Exchange, Queue

from jobs.settings import Settings
from jobs.tasks import RECONSTRUCT_TASK, WEBHOOK_TASK


def make_celery(settings: Settings, *, include: Sequence[str] = ()) -> Celery:
    app = Celery("to2cad", include=list(include))
    queue = settings.queue_name
    app.conf.update(
        broker_url=settings.effective_broker_url,
        broker_transport_options=settings.broker_transport_options(),
        broker_connection_retry_on_startup=True,
        broker_connection_max_retries=None,
        result_backend=None,
        task_ignore_result=True,
        task_store_errors_even_if_ignored=False,
        task_always_eager=False,
        task_serializer="json",
        accept_content=["json"],
        # Long, idempotent tasks: acknowledge after the work, one at a time per process,
        # and put the message back if the process executing it dies.
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        worker_prefetch_multiplier=1,
        worker_cancel_long_running_tasks_on_connection_loss=True,
        task_soft_time_limit=settings.task_soft_time_limit_s,
        task_time_limit=settings.task_hard_time_limit_s,
        task_create_missing_queues=False,
        task_queues=(Queue(queue, Exchange(queue, type="direct"), routing_key=queue),),
        task_default_queue=queue,
        task_default_exchange=queue,
        task_default_routing_key=queue,
        task_routes={name: {"queue": queue, "routing_key": queue}
                     for name in (RECONSTRUCT_TASK, WEBHOOK_TASK)},
        worker_hijack_root_logger=False,
        worker_send_task_events=False,
        enable_utc=True,
        timezone="UTC",
    )
    return app


def enqueue_reconstruct(app: Celery, job_id: str) -> str:
    """Publish ``to2cad.reconstruct(job_id)``; the job id doubles as the task id."""
    app.send_task(RECONSTRUCT_TASK, args=[job_id], task_id=job_id, retry=True,
                  retry_policy={"max_retries": 3, "interval_start": 0.2, "interval_step": 0.5})
    return job_id


def enqueue_webhook(app: Celery, job_id: str, attempt: int = 1, *, countdown_s: float = 0.0
                    ) -> None:
    """Publish ``to2cad.webhook(job_id, attempt)``, optionally delayed."""
    app.send_task(WEBHOOK_TASK, args=[job_id, attempt], countdown=countdown_s or None,
                  retry=True,
                  retry_policy={"max_retries": 3, "interval_start": 0.2, "interval_step": 0.5})


def revoke(app: Celery, task_id: str) -> None:
    """Broadcast a revoke: a queued message of the task is discarded by every worker.

    A running task is not signalled from here: the worker's main process sees the
    job cancelled in the ledger and stops the pool process itself, SIGTERM then
    SIGKILL after ``TO2CAD_CANCEL_GRACE_S`` (``worker.supervision``); the task also
    stops at its next progress report. (Celery's ``terminate=True`` sent one SIGTERM,
    which a pool process stuck in a C extension outlived, and dropped the request from
    the worker's active set, so nothing could follow it up.)
    """
    app.control.revoke(task_id)


#: kombu's Redis transport keeps priorities 0, 3, 6, 9 in separate lists
_REDIS_PRIORITY_STEPS = (0, 3, 6, 9)
_REDIS_PRIORITY_SEP = "\x06\x16"


def queue_depth(app: Celery, queue: str) -> int:
    """Messages waiting in ``queue`` (not counting those a worker has taken)."""
    options = app.conf.broker_transport_options or {}
    if "data_folder_in" in options:  # filesystem broker: one file per message
        folder = Path(options["data_folder_in"])
        return sum(1 for _ in folder.glob(f"*.{queue}.msg")) if folder.is_dir() else 0
    with app.connection_for_read() as connection:
        client = connection.default_channel.client
        keys = [queue if p == 0 else f"{queue}{_REDIS_PRIORITY_SEP}{p}"
                for p in _REDIS_PRIORITY_STEPS]
        return int(sum(client.llen(key) for key in keys))


#: More waiting messages than this are not read by :func:`waiting_task_ids` (None).
MAX_SCANNED_MESSAGES = 10_000


def waiting_task_ids(app: Celery, queue: str) -> set[str] | None:
    """Task ids of the messages waiting in ``queue``; None when they cannot all be read
    (more than :data:`MAX_SCANNED_MESSAGES`, or one unreadable: being written)."""
    options = app.conf.broker_transport_options or {}
    if "data_folder_in" in options:
        folder = Path(options["data_folder_in"])
        files = sorted(folder.glob(f"*.{queue}.msg")) if folder.is_dir() else []
        if len(files) > MAX_SCANNED_MESSAGES:
            return None
        raws: list[bytes] = []
        for path in files:
            try:
                raws.append(path.read_bytes())
            except FileNotFoundError:
                continue  # taken by a worker meanwhile
    else:
        with app.connection_for_read() as connection:
            client = connection.default_channel.client
            keys = [queue if p == 0 else f"{queue}{_REDIS_PRIORITY_SEP}{p}"
                    for p in _REDIS_PRIORITY_STEPS]
            if sum(int(client.llen(key)) for key in keys) > MAX_SCANNED_MESSAGES:
                return None
            raws = [raw for key in keys for raw in client.lrange(key, 0, MAX_SCANNED_MESSAGES)]
    ids = set()
    for raw in raws:
        try:
            ids.add(str(json.loads(raw)["headers"]["id"]))
        except (ValueError, KeyError, TypeError):
            return None
    return ids


def check_broker(app: Celery, *, timeout_s: float = 3.0) -> None:
    """Raise if the broker cannot be reached within ``timeout_s``."""
    options = app.conf.broker_transport_options or {}
    with app.connection_for_write() as connection:
        connection.ensure_connection(max_retries=1, timeout=timeout_s)
        if connection.transport_cls == "filesystem" or "data_folder_in" in options:
            folder = Path(options["data_folder_in"])
            if not (folder.is_dir() and os.access(folder, os.W_OK)):
                raise OSError(f"broker folder {folder} is not writable")
            return
        client = getattr(connection.default_channel, "client", None)
        if client is not None and hasattr(client, "ping"):
            client.ping()
