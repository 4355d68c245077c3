"""The worker's one task, ``to2cad.reconstruct(job_id)``: thin glue around the pipeline.

Load the job's inputs from storage, run ``pipeline.run.run_pipeline`` with a
progress callback that writes the ledger (and stops the run if the job was
cancelled), store every artifact atomically, mark the job finished.

Failure policy (the worker itself survives all of them):

* ``InvalidInput`` / ``PipelineError``: job failed with the error's code, no retry;
* database, broker or storage trouble (``OSError``, SQLAlchemy/kombu
  ``OperationalError``, Redis connection errors): retried with exponential backoff;
* anything else: job failed ``internal_error``, logged with the traceback;
* the soft time limit: job failed ``time_limit_exceeded``; the hard limit (the
  process is killed) is recorded by :meth:`JobTask.on_failure` in the parent;
* ``TO2CAD_TASK_MEMORY_LIMIT_MB``: the task runs under that ``RLIMIT_AS``; a
  ``MemoryError``, or a failed allocation another library reports its own way
  (libpq's "out of memory", ``ENOMEM``), fails the job ``memory_limit_exceeded``
  (the limit is lifted again afterwards, so the pool process serves the next task);
* an artifact that cannot be written: retried like storage trouble, then
  ``artifact_write_failed``; artifacts are recorded in the ledger only once all
  are stored, so a failed write never leaves a partial set visible.

While an attempt runs, a thread records a heartbeat every
``TO2CAD_HEARTBEAT_INTERVAL_S``; the watchdog (``jobs.watchdog``) re-enqueues or
fails running jobs whose heartbeat is older than ``TO2CAD_HEARTBEAT_TIMEOUT_S``,
and a delivery of a job another live worker holds is dropped.
Every terminal state enqueues ``to2cad.webhook`` if the job has a callback.

Idempotency: a job already in a terminal state is never re-run; artifacts are
stored and recorded by name, so a re-delivered job overwrites, never duplicates.

Variants (``job.parent_id`` set, ``POST /v1/jobs/{id}/variants``): the same task
runs ``pipeline.run.run_variant`` from the analysis a first job stored in its
``state`` area (``inputs.source_job``: that job, whose stored inputs give the
load case); without it the job fails ``parent_state_missing``. A first job
stores its analysis there next to its artifacts.
"""

from __future__ import annotations

import errno
import logging
import os
import resource
import socket
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import timedelta
from pathlib import Path
from typing import Any

from celery import Task
from celery.exceptions import SoftTimeLimitExceeded, TimeLimitExceeded
from kombu.exceptions import OperationalError as BrokerOperationalError
from redis.exceptions import ConnectionError as RedisConnectionError
from redis.exceptions import TimeoutError as RedisTimeoutError
from sqlalchemy.exc import OperationalError as DatabaseOperationalError

from jobs.ledger import JobView, stage_name
from jobs.logs import job_logger
from jobs.models import utcnow
from jobs.params import JobParams
from jobs.queue import enqueue_webhook
from jobs.runtime import Runtime, open_runtime
from jobs.settings import get_settings
from jobs.states import IllegalTransition, JobStatus
from jobs.storage import ANALYSIS_STATE
from jobs.tasks import RECONSTRUCT_TASK
from pipeline.analysis import Analysis, analysis_from_bytes
from pipeline.errors import InvalidInput, PipelineError
from pipeline.params import ReconstructParams
from pipeline.run import JobInputs, run_pipeline, run_variant
from worker.celery_app import app

log = logging.getLogger(__name__)

RETRYABLE = (OSError, DatabaseOperationalError, BrokerOperationalError, RedisConnectionError,
             RedisTimeoutError)
#: re-deliveries after a worker died mid-job (on top of the retries for transient errors)
MAX_WORKER_LOSSES = 3

_runtime: tuple[int, Runtime] | None = None


def runtime() -> Runtime:
    """This process's runtime; rebuilt after a fork so no DB connection is shared."""
    global _runtime
    if _runtime is None or _runtime[0] != os.getpid():
        _runtime = (os.getpid(), open_runtime(get_settings(), apply_migrations=False))
    return _runtime[1]


class JobCancelled(Exception):
    """Raised from the progress callback when the ledger says the job was cancelled."""


class ArtifactWriteFailed(OSError):
    """Storing an artifact failed (disk full, read-only, ...); nothing was recorded."""


class JobTask(Task):
    """Base class recording failures Celery handles outside the task body."""

    def on_failure(self, exc: BaseException, task_id: str, args: Any, kwargs: Any,
                   einfo: Any) -> None:
        # Runs in the worker's main process when the hard time limit killed the child.
        if isinstance(exc, TimeLimitExceeded) and args:
            _fail(runtime(), str(args[0]), "time_limit_exceeded",
                  "The job exceeded the hard time limit and was stopped.")


@app.task(name=RECONSTRUCT_TASK, bind=True, base=JobTask, acks_late=True,
          max_retries=get_settings().task_max_retries)
def reconstruct(self: Task, job_id: str) -> None:
    rt = runtime()
    jlog = job_logger(__name__, job_id, attempt=self.request.retries)
    try:
        _reconstruct(rt, job_id)
    except RETRYABLE as exc:
        if self.request.retries >= self.max_retries:
            jlog.exception("transient failure persisted; giving up")
            if isinstance(exc, ArtifactWriteFailed):
                _fail(rt, job_id, "artifact_write_failed", f"Could not store an artifact: {exc}")
            else:
                _fail(rt, job_id, "service_unavailable",
                      f"Storage, database or broker unavailable: {exc}")
            return
        try:  # the retry must not find this attempt's heartbeat and think the job is held
            rt.ledger.clear_heartbeat(job_id)
        except RETRYABLE:
            pass  # the database is down: the retry waits for the heartbeat to go stale
        countdown = rt.settings.task_retry_backoff_s * (2 ** self.request.retries)
        jlog.warning("transient failure, retrying in %.1f s: %s", countdown, exc)
        raise self.retry(exc=exc, countdown=countdown) from exc


def _reconstruct(rt: Runtime, job_id: str) -> None:
    jlog = job_logger(__name__, job_id)
    job = rt.ledger.get(job_id)
    if job is None:
        jlog.warning("job not in the ledger (deleted?); dropping the task")
        return
    if job.status.is_terminal:
        jlog.info("job already %s; not re-running", job.status.value)
        return
    if job.status is JobStatus.RUNNING and _heartbeat_is_fresh(rt, job):
        jlog.info("job is held by live worker %s; dropping this delivery", job.worker)
        return
    if job.attempts >= MAX_WORKER_LOSSES + rt.settings.task_max_retries:
        _fail(rt, job_id, "worker_lost", "The job crashed its worker too many times.")
        return
    me = f"{socket.gethostname()}:{os.getpid()}"
    try:  # the claim: of two deliveries racing here one wins, its attempt is its token
        job = rt.ledger.start_attempt(
            job_id, worker=me,
            stale_before=utcnow() - timedelta(seconds=rt.settings.stale_after_s))
    except IllegalTransition as exc:
        jlog.info("job not claimed (%s: finished, cancelled, or held by a live attempt)",
                  exc.current)
        return
    attempt = job.attempts
    jlog.info("job started (attempt %d)", attempt)
    try:
        with _heartbeat(rt, job_id, me, attempt), \
                _memory_ceiling(rt.settings.task_memory_limit_mb):
            _run(rt, job)
    except JobCancelled:
        jlog.info("job cancelled; stopped cooperatively")
    except MemoryError:
        jlog.warning("memory limit exceeded")
        _fail(rt, job_id, "memory_limit_exceeded", _MEMORY_MESSAGE, attempt=attempt)
    except PipelineError as exc:
        if _caused_by(exc, MemoryError):
            jlog.warning("memory limit exceeded (in a stage)")
            _fail(rt, job_id, "memory_limit_exceeded", _MEMORY_MESSAGE, attempt=attempt)
            return
        if _caused_by(exc, SoftTimeLimitExceeded):  # a stage wrapped the limit as its failure
            jlog.warning("soft time limit exceeded")
            _fail(rt, job_id, "time_limit_exceeded", "The job exceeded its time limit.",
                  attempt=attempt)
            return
        if _caused_by(exc, ImportError):
            # A native module failed to load in this pool process (seen once with
            # pymeshlab: "initialization failed"); every later job here would fail
            # with "type ... is already registered". Leave the process: the pool
            # replaces it and the message is re-delivered (bounded by MAX_WORKER_LOSSES).
            jlog.error("a module failed to import in this process; exiting: %s", exc.message)
            os._exit(70)
        jlog.info("job failed: %s", exc.message, extra={"code": exc.code})
        _fail(rt, job_id, exc.code, exc.message, attempt=attempt)
    except SoftTimeLimitExceeded:
        jlog.warning("soft time limit exceeded")
        _fail(rt, job_id, "time_limit_exceeded", "The job exceeded its time limit.",
              attempt=attempt)
    except RETRYABLE:
        raise
    except Exception as exc:
        if _caused_by(exc, MemoryError):
            jlog.warning("memory limit exceeded (wrapped)")
            _fail(rt, job_id, "memory_limit_exceeded", _MEMORY_MESSAGE, attempt=attempt)
            return
        jlog.exception("internal error")
        _fail(rt, job_id, "internal_error", f"Internal error: {type(exc).__name__}.",
              attempt=attempt)


_MEMORY_MESSAGE = "The job exceeded its memory limit (TO2CAD_TASK_MEMORY_LIMIT_MB)."


def _heartbeat_is_fresh(rt: Runtime, job: JobView) -> bool:
    if job.heartbeat_at is None:
        return False
    return utcnow() - job.heartbeat_at < timedelta(seconds=rt.settings.stale_after_s)


@contextmanager
def _heartbeat(rt: Runtime, job_id: str, worker: str, attempt: int) -> Iterator[None]:
    """Record a heartbeat every interval from a thread while the block runs."""
    stop = threading.Event()

    def beat() -> None:
        while not stop.wait(rt.settings.heartbeat_every_s):
            try:
                if not rt.ledger.heartbeat(job_id, worker=worker, attempt=attempt):
                    return  # finished, cancelled, or taken over by another attempt
            except Exception as exc:  # the database is down: the watchdog decides later
                log.warning("heartbeat failed: %s", exc, extra={"job_id": job_id})

    thread = threading.Thread(target=beat, name=f"heartbeat-{job_id[:8]}", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(timeout=5)


@contextmanager
def _memory_ceiling(limit_mb: int | None) -> Iterator[None]:
    """Run the block under ``RLIMIT_AS = limit_mb`` (soft limit), restored afterwards."""
    if limit_mb is None:
        yield
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    limit = limit_mb * 1024 * 1024
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    try:
        yield
    except MemoryError:
        raise
    except Exception as exc:
        # Under the ceiling a failed allocation does not always surface as MemoryError:
        # libpq reports it as psycopg's DatabaseError "out of memory for query result",
        # mmap as OSError ENOMEM, and a C extension that does not check its malloc as
        # SystemError. Any of them, or any failure while the address space is at the
        # ceiling, is the ceiling, not an internal error.
        if _out_of_memory(exc) or _at_ceiling(limit):
            raise MemoryError(f"{type(exc).__name__}: {exc}") from exc
        raise
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


_OOM_WORDS = ("out of memory", "allocate memory")  # libpq: "cannot allocate memory for …"
CEILING_HEADROOM_MB = 32  # less free address space than this is "at the ceiling"


def _at_ceiling(limit: int) -> bool:
    """Whether this process's address space is within the headroom of ``limit`` bytes."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return False
    return pages * resource.getpagesize() > limit - CEILING_HEADROOM_MB * 2**20


def _out_of_memory(exc: BaseException) -> bool:
    """Whether ``exc`` or anything in its chain is a failed allocation."""
    seen: BaseException | None = exc
    while seen is not None:
        if isinstance(seen, MemoryError):
            return True
        if isinstance(seen, OSError) and seen.errno == errno.ENOMEM:
            return True
        if any(word in str(seen).lower() for word in _OOM_WORDS):
            return True
        seen = seen.__cause__ or seen.__context__
    return False


def _run(rt: Runtime, job: JobView) -> None:
    jlog = job_logger(__name__, job.id)
    analysis = load_parent_analysis(rt, job) if job.parent_id is not None else None
    inputs = load_inputs(rt, job)
    params = ReconstructParams(**JobParams.model_validate(job.params).pipeline_kwargs())

    current = {"stage": ""}

    def on_progress(stage: str, fraction: float) -> None:
        # None: another attempt holds the job now (re-queued while this one was stuck)
        status = rt.ledger.record_progress(job.id, stage, fraction, attempt=job.attempts)
        top = stage_name(stage)
        level = logging.INFO if top != current["stage"] else logging.DEBUG
        current["stage"] = top
        jlog.log(level, "%s %.0f%%", stage, 100 * fraction, extra={"stage": top})
        if status is not JobStatus.RUNNING:
            raise JobCancelled(job.id)

    def on_warning(text: str) -> None:
        rt.ledger.add_warning(job.id, text, attempt=job.attempts)
        jlog.warning("%s", text, extra={"stage": current["stage"]})

    if analysis is not None:
        output = run_variant(analysis, inputs, params, on_progress, on_warning=on_warning)
    else:
        output = run_pipeline(inputs, params, on_progress=on_progress, on_warning=on_warning)
    if not _still_holds(rt, job):
        raise JobCancelled(job.id)  # cancelled, failed or re-queued meanwhile: store nothing
    stored = []
    try:
        for name, data in output.artifacts.items():
            stored.append(rt.storage.put_bytes(job.id, "artifacts", name, bytes(data)))
        if output.state is not None:  # private: for variants, never listed as an artifact
            rt.storage.put_bytes(job.id, "state", ANALYSIS_STATE, output.state)
    except OSError as exc:
        if _still_holds(rt, job):  # else the files may be the live attempt's: leave them
            rt.storage.delete_area(job.id, "artifacts")
            rt.storage.delete_area(job.id, "state")
        raise ArtifactWriteFailed(exc.errno, f"{type(exc).__name__}: {exc}") from exc
    for item in stored:  # only now visible: all artifacts or none
        if not rt.ledger.put_artifact(job.id, item.name, size=item.size,
                                      media_type=item.media_type, sha256=item.sha256,
                                      attempt=job.attempts):
            raise JobCancelled(job.id)  # another attempt holds the job now: list nothing
    try:
        done = rt.ledger.finish(job.id, JobStatus.SUCCEEDED, attempt=job.attempts)
    except IllegalTransition as exc:
        raise JobCancelled(job.id) from exc
    jlog.info("job succeeded", extra={"stage": "done"})
    notify(done)


def _still_holds(rt: Runtime, job: JobView) -> bool:
    """Whether ``job``'s attempt still holds the running job (the fencing token)."""
    holder = rt.ledger.holders([job.id]).get(job.id)
    return holder is not None and holder.status is JobStatus.RUNNING \
        and holder.attempts == job.attempts


class ParentStateMissing(PipelineError):
    """A variant's source job no longer has (readable) stored analysis or inputs."""

    def __init__(self, message: str) -> None:
        super().__init__(message, code="parent_state_missing")


def load_parent_analysis(rt: Runtime, job: JobView) -> Analysis:
    """The analysis a variant starts from (stored by its source job)."""
    source = job.inputs.get("source_job") or job.parent_id
    assert source is not None
    try:
        data = rt.storage.read_bytes(source, "state", ANALYSIS_STATE)
    except FileNotFoundError:
        raise ParentStateMissing(
            f"The stored analysis of job {source} is gone (the job was deleted, or ran "
            "before variants existed); submit the model again as a new job.") from None
    try:
        return analysis_from_bytes(data)
    except InvalidInput as exc:
        raise ParentStateMissing(f"The stored analysis of job {source} cannot be read "
                                 f"({exc.message}); submit the model again.") from exc


def load_inputs(rt: Runtime, job: JobView) -> JobInputs:
    """The job's uploaded files (``job.inputs``: role -> stored name) as ``JobInputs``;
    a variant's are those of its source job (``inputs.source_job``)."""
    names: dict[str, str] = job.inputs.get("files", {})
    holder = job.inputs.get("source_job") or job.id

    def read(role: str) -> bytes | None:
        name = names.get(role)
        if not name:
            return None
        try:
            return rt.storage.read_bytes(holder, "inputs", name)
        except FileNotFoundError:
            if holder != job.id:
                raise ParentStateMissing(f"The inputs of job {holder} are gone; submit "
                                         "the model again as a new job.") from None
            raise

    model = read("model")
    if model is None:
        raise FileNotFoundError(f"job {job.id} has no stored model")
    return JobInputs(
        model=model,
        model_filename=job.inputs.get("model_filename", "model.stl"),
        design_space=read("design_space"),
        non_design=read("non_design"),
        load_case=read("load_case"),
    )


def _caused_by(exc: BaseException, kind: type[BaseException]) -> bool:
    seen: BaseException | None = exc
    while seen is not None:
        if isinstance(seen, kind):
            return True
        seen = seen.__cause__ or seen.__context__
    return False


def _fail(rt: Runtime, job_id: str, code: str, message: str, *,
          attempt: int | None = None) -> None:
    """Mark the job failed (only while ``attempt`` holds it, when given) and notify."""
    try:
        job = rt.ledger.finish(job_id, JobStatus.FAILED, error_code=code, error_message=message,
                               attempt=attempt)
    except IllegalTransition:
        log.info("job already terminal; failure %s not recorded", code, extra={"job_id": job_id})
        return
    notify(job)


def notify(job: JobView) -> None:
    """Enqueue the webhook of a job that just reached a terminal state (never raises)."""
    if not job.callback_url:
        return
    try:
        enqueue_webhook(app, job.id)
    except Exception as exc:
        log.error("could not enqueue the webhook: %s", exc, extra={"job_id": job.id})
