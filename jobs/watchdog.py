"""The watchdog: jobs nobody is working on are re-queued, or failed ``heartbeat_lost``.

Runs as a thread in every API process (``to2cad api`` and ``serve``), every
``TO2CAD_WATCHDOG_INTERVAL_S``:

* a **running** job whose heartbeat (and last progress) is older than
  ``TO2CAD_HEARTBEAT_TIMEOUT_S`` lost its worker (killed, host gone, frozen, its
  message lost with a Redis restart): put back to ``queued`` and re-enqueued, at most
  ``TO2CAD_WATCHDOG_MAX_REQUEUES`` times, then failed ``heartbeat_lost``. Whatever the
  queue holds: so it is re-queued within the heartbeat timeout plus one interval;
* a **queued** job untouched for as long whose id is in no waiting message lost its
  message (a broker restart without persistence): re-enqueued. When the waiting
  messages cannot be read (more than ``jobs.queue.MAX_SCANNED_MESSAGES``), only once
  the queue is empty.

No double execution: a delivery claims its job with one conditional ``UPDATE``
(``Ledger.start_attempt(stale_before=...)``: queued, or running with a stale
heartbeat), and the attempt number it gets fences every later write of that attempt
(progress, heartbeat, the final state): a first attempt that comes back after the
job was re-queued and started again writes nothing. A duplicate message is harmless:
the task drops a delivery for a job another live attempt holds, and never re-runs a
finished job. Several API processes may sweep at once: each re-queue is a
conditional ``UPDATE`` too, so one process wins.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field
from datetime import timedelta

from celery import Celery

from jobs.ledger import JobView
from jobs.models import utcnow
from jobs.queue import enqueue_reconstruct, enqueue_webhook, queue_depth, waiting_task_ids
from jobs.runtime import Runtime
from jobs.states import IllegalTransition, JobStatus

log = logging.getLogger(__name__)


@dataclass
class SweepResult:
    requeued: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)


def sweep(runtime: Runtime, celery: Celery) -> SweepResult:
    """One pass over abandoned jobs (see the module docstring)."""
    settings, ledger = runtime.settings, runtime.ledger
    cutoff = utcnow() - timedelta(seconds=settings.stale_after_s)
    result = SweepResult()
    for job in ledger.stale_jobs(cutoff):
        if job.requeues >= settings.watchdog_max_requeues:
            _fail_lost(runtime, celery, job, result)
        elif ledger.requeue_stale(job.id, cutoff):
            enqueue_reconstruct(celery, job.id)
            result.requeued.append(job.id)
            log.warning("no heartbeat; job re-queued", extra={"job_id": job.id,
                                                                "stage": job.stage})
    waiting = ledger.queued_before(cutoff)
    if not waiting:
        return result
    have_message = waiting_task_ids(celery, settings.queue_name)
    if have_message is None and queue_depth(celery, settings.queue_name) > 0:
        return result  # cannot tell which jobs have a message: decide once it drained
    for job in waiting:
        if have_message is not None and job.id in have_message:
            continue
        if ledger.claim_requeue(job.id, cutoff):
            enqueue_reconstruct(celery, job.id)
            result.requeued.append(job.id)
            log.warning("queued job without a message; re-enqueued", extra={"job_id": job.id})
    return result


def _fail_lost(runtime: Runtime, celery: Celery, job: JobView, result: SweepResult) -> None:
    try:
        done = runtime.ledger.finish(
            job.id, JobStatus.FAILED, error_code="heartbeat_lost",
            error_message="The job's worker stopped responding (no heartbeat for "
            f"{runtime.settings.stale_after_s:g} s).")
    except IllegalTransition:
        return
    result.failed.append(job.id)
    log.error("no heartbeat; job failed", extra={"job_id": job.id, "code": "heartbeat_lost"})
    if done.callback_url:
        enqueue_webhook(celery, job.id)


class Watchdog:
    """Runs :func:`sweep` every interval in a daemon thread until stopped."""

    def __init__(self, runtime: Runtime, celery: Celery) -> None:
        self.runtime, self.celery = runtime, celery
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="watchdog", daemon=True)

    def start(self) -> Watchdog:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def _loop(self) -> None:
        while not self._stop.wait(self.runtime.settings.watchdog_interval_s):
            try:
                sweep(self.runtime, self.celery)
            except Exception as exc:  # database or broker down: try again next time
                log.warning("watchdog sweep failed: %s", exc)
