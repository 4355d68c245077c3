"""Supervision of the pool processes, from the worker's main process.

A pool process can be held by a job it cannot leave on its own: a stage stuck in
a C extension (an OpenCASCADE boolean that never ends) reports no progress, so it
never sees a cancel at its next report, and a SIGTERM may be caught or ignored
(the pool process of issue 17 ran on for over a minute after one). So every
``TO2CAD_SUPERVISE_INTERVAL_S`` the main process looks at the job each of its pool
processes runs (Celery's active requests: job id and pool pid) in the ledger:

* running, held by that process, and no progress report for its stage's budget
  (``Settings.stage_budget_s``: ``TO2CAD_STAGE_TIMEOUT_S``, per stage
  ``TO2CAD_STAGE_TIMEOUTS_S``): failed ``stage_timeout`` (fenced by its attempt),
  then stopped as below;
* terminal (cancelled, failed by the watchdog or a timeout) or deleted: SIGTERM after
  ``COOPERATIVE_STOP_S`` (the task's own stop at its next progress report comes
  first), SIGKILL once ``TO2CAD_CANCEL_GRACE_S`` more has passed;
* held by another process (re-queued while this one was stuck, started again
  elsewhere) or queued, for longer than the grace (a task claims its job within
  milliseconds of its start): stopped the same way.

Billiard replaces a killed pool process at once, so the worker takes the next job;
the killed task's message comes back (``acks_late``, reject on worker lost) and is
dropped, since its job is terminal or held by another attempt. Before each signal
the request is looked up again: a pool process that moved on to another job is not
signalled.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from celery import Celery, bootsteps

from jobs.ledger import Holder, Ledger, stage_name
from jobs.models import utcnow
from jobs.queue import enqueue_webhook
from jobs.settings import Settings
from jobs.states import IllegalTransition, JobStatus
from jobs.tasks import RECONSTRUCT_TASK
from worker.poollock import StaleLockWatch, result_queue_lock

log = logging.getLogger(__name__)

#: seconds a cancelled job's task has to stop at its next progress report before SIGTERM
COOPERATIVE_STOP_S = 2.0
#: (job id, pool process id) of every reconstruct task a pool process is running
ActiveFn = Callable[[], list[tuple[str, int]]]


@dataclass
class _Stopping:
    """A pool process being stopped: when it was first found off its job, signals sent."""

    since: float
    terminal: bool
    #: the task may still stop itself (False: it was failed for a silent stage)
    may_stop_itself: bool = True
    sent_term: bool = False
    sent_kill: bool = False


def stage_timed_out(holder: Holder, settings: Settings, now: datetime) -> float | None:
    """The stage's budget (s) if ``holder``'s job went without progress for longer."""
    budget = settings.stage_budget_s(stage_name(holder.stage) if holder.stage else None)
    silent_s = (now - holder.updated_at).total_seconds()
    return budget if silent_s > budget else None


class PoolSupervisor:
    """Stage budgets and hard stops of the pool processes (see the module docstring)."""

    def __init__(self, ledger: Ledger, settings: Settings, active: ActiveFn, *,
                 celery: Celery | None = None, hostname: str | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 lock_watch: StaleLockWatch | None = None) -> None:
        self.ledger, self.settings, self.active = ledger, settings, active
        self.lock_watch = lock_watch
        self.celery = celery
        self.hostname = hostname or socket.gethostname()
        self.clock = clock
        self._stopping: dict[tuple[str, int], _Stopping] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- one pass -----------------------------------------------------------

    def tick(self) -> None:
        """Look at every active job once; fail, signal or kill as the docstring says."""
        if self.lock_watch is not None:
            self.lock_watch.check(self.clock())
        active = self.active()
        holders = self.ledger.holders(sorted({job_id for job_id, _ in active}))
        now_utc, now = utcnow(), self.clock()
        for key in [k for k in self._stopping if k not in active]:
            del self._stopping[key]  # the task ended (or its process is gone)
        for job_id, pid in active:
            holder = holders.get(job_id)
            me = f"{self.hostname}:{pid}"
            if holder is not None and holder.status is JobStatus.RUNNING \
                    and holder.worker == me:
                budget = stage_timed_out(holder, self.settings, now_utc)
                if budget is None or not self._fail_stage_timeout(job_id, holder, budget):
                    self._stopping.pop((job_id, pid), None)
                    continue
                holder = None  # failed just now: stop it like a cancelled job
                terminal, silent = True, True
            else:
                terminal, silent = holder is None or holder.status.is_terminal, False
            state = self._stopping.setdefault((job_id, pid), _Stopping(now, terminal))
            state.terminal = state.terminal or terminal
            state.may_stop_itself = state.may_stop_itself and not silent
            self._stop_process(job_id, pid, state, now)

    def _fail_stage_timeout(self, job_id: str, holder: Holder, budget_s: float) -> bool:
        stage = stage_name(holder.stage) if holder.stage else None
        where = f"The {stage} stage" if stage else "The job's first stage"
        if holder.stage and holder.stage != stage:
            where += f" (at {holder.stage!r})"
        try:
            done = self.ledger.finish(
                job_id, JobStatus.FAILED, error_code="stage_timeout",
                error_message=f"{where} reported no progress for {budget_s:g} s; its worker "
                "process was stopped.", attempt=holder.attempts)
        except IllegalTransition:
            return False  # it moved meanwhile: look again next time
        log.error("stage timeout; job failed", extra={"job_id": job_id, "stage": stage,
                                                      "code": "stage_timeout"})
        if done.callback_url and self.celery is not None:
            try:
                enqueue_webhook(self.celery, job_id)
            except Exception as exc:
                log.error("could not enqueue the webhook: %s", exc, extra={"job_id": job_id})
        return True

    def _stop_process(self, job_id: str, pid: int, state: _Stopping, now: float) -> None:
        grace = self.settings.cancel_grace_s
        # A job that is not terminal (queued, another holder) may be a task just starting:
        # it gets the grace before the SIGTERM, and the SIGKILL a grace later. A cancelled
        # job's task stops itself at its next progress report: it gets a moment for that
        # first. A SIGTERM that met the task's own ending killed the pool process while it
        # held the pool's result-queue lock (billiard's shared SemLock, the filesystem
        # broker's pool), and its replacement then waited for that lock forever.
        wait = grace if not state.terminal else \
            min(COOPERATIVE_STOP_S, grace) if state.may_stop_itself else 0.0
        term_at = state.since + wait
        if not state.sent_term and now >= term_at:
            if self._signal(job_id, pid, signal.SIGTERM):
                state.sent_term = True
                log.warning("pool process %d still runs a job it no longer holds; SIGTERM",
                            pid, extra={"job_id": job_id})
        if state.sent_term and not state.sent_kill and now >= term_at + grace:
            if self._signal(job_id, pid, signal.SIGKILL):
                state.sent_kill = True
                log.error("pool process %d ignored SIGTERM for %.1f s; SIGKILL", pid, grace,
                          extra={"job_id": job_id})

    def _signal(self, job_id: str, pid: int, sig: int) -> bool:
        if (job_id, pid) not in self.active():  # it moved on meanwhile: leave it alone
            return False
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            return False
        if self.lock_watch is not None:
            self.lock_watch.killed(self.clock())
        return True

    # -- the thread ---------------------------------------------------------

    def start(self) -> PoolSupervisor:
        self._thread = threading.Thread(target=self._loop, name="pool-supervisor", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def _loop(self) -> None:
        while not self._stop.wait(self.settings.supervise_interval_s):
            try:
                self.tick()
            except Exception as exc:  # the database is down: try again next time
                log.warning("pool supervision failed: %s", exc)


def celery_active_jobs() -> list[tuple[str, int]]:
    """(job id, pool pid) of the reconstruct tasks this worker's pool runs now."""
    from celery.worker import state

    found = []
    for request in list(state.active_requests):
        pid = getattr(request, "worker_pid", None)
        if request.name == RECONSTRUCT_TASK and pid:
            found.append((str(request.id), int(pid)))
    return found


def supervision_step(settings: Settings, open_ledger: Callable[[], Ledger]) -> type:
    """A Celery worker bootstep running a :class:`PoolSupervisor` beside the pool."""

    class PoolSupervision(bootsteps.StartStopStep):
        requires = {"celery.worker.components:Pool"}

        def __init__(self, worker: Any, **kwargs: Any) -> None:
            super().__init__(worker, **kwargs)
            self.supervisor: PoolSupervisor | None = None

        def start(self, worker: Any) -> None:
            ledger = open_ledger()
            # Pool processes forked later inherit the engine's connections: never theirs.
            os.register_at_fork(after_in_child=lambda: ledger.engine.dispose(close=False))
            watch = StaleLockWatch(lambda: result_queue_lock(worker.pool))
            self.supervisor = PoolSupervisor(ledger, settings, celery_active_jobs,
                                             celery=worker.app, lock_watch=watch).start()

        def stop(self, worker: Any) -> None:
            if self.supervisor is not None:
                self.supervisor.stop()

    return PoolSupervision
