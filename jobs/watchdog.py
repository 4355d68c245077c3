"""The watchdog: jobs nobody is working on are re-enqueued, or failed ``heartbeat_lost``.

Runs as a thread in every API process (``to2cad api`` and ``serve``), every
``TO2CAD_WATCHDOG_INTERVAL_S``:

* a **running** job whose heartbeat is older than ``TO2CAD_HEARTBEAT_TIMEOUT_S``
  lost its worker (killed, host gone, its message lost with a Redis restart):
  re-enqueued, at most ``TO2CAD_WATCHDOG_MAX_REQUEUES`` times, then failed
  with ``heartbeat_lost``;
* a **queued** job untouched for as long lost its message (a broker restart
  without persistence): re-enqueued.

Both only while the broker queue is *empty*: a waiting message means workers
are busy or away, and re-enqueuing (or failing) then would only pile up
duplicates or fail jobs a returning worker would have run.

Several API processes may sweep at once: each re-enqueue is claimed with a
conditional ``UPDATE`` (:meth:`Ledger.claim_requeue`), so one process wins.
A duplicate message is harmless: the task drops a delivery for a job another
live worker holds, and never re-runs a finished job.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field
from datetime import timedelta

from celery import Celery

from jobs.models import utcnow
from jobs.queue import enqueue_reconstruct, enqueue_webhook, queue_depth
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
    stale, waiting = ledger.stale_jobs(cutoff), ledger.queued_before(cutoff)
    if not (stale or waiting) or queue_depth(celery, settings.queue_name) > 0:
        # Messages are waiting: workers are busy or away, and re-enqueuing (or failing)
        # now would only pile up duplicates; decide once the queue has drained.
        return result
    for job in stale:
        if job.requeues >= settings.watchdog_max_requeues:
            try:
                done = ledger.finish(job.id, JobStatus.FAILED, error_code="heartbeat_lost",
                                     error_message="The job's worker stopped responding "
                                     f"(no heartbeat for {settings.stale_after_s:g} s).")
            except IllegalTransition:
                continue
            result.failed.append(job.id)
            log.error("no heartbeat; job failed", extra={"job_id": job.id, "code":
                                                         "heartbeat_lost"})
            if done.callback_url:
                enqueue_webhook(celery, job.id)
        elif ledger.claim_requeue(job.id, cutoff):
            enqueue_reconstruct(celery, job.id)
            result.requeued.append(job.id)
            log.warning("no heartbeat; job re-enqueued", extra={"job_id": job.id})
    for job in waiting:
        if ledger.claim_requeue(job.id, cutoff):
            enqueue_reconstruct(celery, job.id)
            result.requeued.append(job.id)
            log.warning("queued job without a message; re-enqueued", extra={"job_id": job.id})
    return result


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
