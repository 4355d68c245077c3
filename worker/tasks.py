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
  process is killed) is recorded by :meth:`JobTask.on_failure` in the parent.

Idempotency: a job already in a terminal state is never re-run; artifacts are
stored and recorded by name, so a re-delivered job overwrites, never duplicates.
"""

from __future__ import annotations

import logging
import os
import socket
from typing import Any

from celery import Task
from celery.exceptions import SoftTimeLimitExceeded, TimeLimitExceeded
from kombu.exceptions import OperationalError as BrokerOperationalError
from redis.exceptions import ConnectionError as RedisConnectionError
from redis.exceptions import TimeoutError as RedisTimeoutError
from sqlalchemy.exc import OperationalError as DatabaseOperationalError

from jobs.ledger import JobView, stage_name
from jobs.logs import job_logger
from jobs.params import JobParams
from jobs.runtime import Runtime, open_runtime
from jobs.settings import get_settings
from jobs.states import IllegalTransition, JobStatus
from jobs.tasks import RECONSTRUCT_TASK
from pipeline.errors import PipelineError
from pipeline.params import ReconstructParams
from pipeline.run import JobInputs, run_pipeline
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
            _fail(rt, job_id, "service_unavailable",
                  f"Storage, database or broker unavailable: {exc}")
            return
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
    if job.attempts >= MAX_WORKER_LOSSES + rt.settings.task_max_retries:
        _fail(rt, job_id, "worker_lost", "The job crashed its worker too many times.")
        return
    try:
        job = rt.ledger.start_attempt(job_id, worker=f"{socket.gethostname()}:{os.getpid()}")
    except IllegalTransition:
        jlog.info("job was finished or cancelled before it started")
        return
    jlog.info("job started (attempt %d)", job.attempts)
    try:
        _run(rt, job)
    except JobCancelled:
        jlog.info("job cancelled; stopped cooperatively")
    except PipelineError as exc:
        if _caused_by(exc, SoftTimeLimitExceeded):  # a stage wrapped the limit as its failure
            jlog.warning("soft time limit exceeded")
            _fail(rt, job_id, "time_limit_exceeded", "The job exceeded its time limit.")
            return
        jlog.info("job failed: %s", exc.message, extra={"code": exc.code})
        _fail(rt, job_id, exc.code, exc.message)
    except SoftTimeLimitExceeded:
        jlog.warning("soft time limit exceeded")
        _fail(rt, job_id, "time_limit_exceeded", "The job exceeded its time limit.")
    except RETRYABLE:
        raise
    except Exception as exc:
        jlog.exception("internal error")
        _fail(rt, job_id, "internal_error", f"Internal error: {type(exc).__name__}.")


def _run(rt: Runtime, job: JobView) -> None:
    jlog = job_logger(__name__, job.id)
    inputs = load_inputs(rt, job)
    params = ReconstructParams(**JobParams.model_validate(job.params).pipeline_kwargs())

    current = {"stage": ""}

    def on_progress(stage: str, fraction: float) -> None:
        status = rt.ledger.record_progress(job.id, stage, fraction)
        top = stage_name(stage)
        level = logging.INFO if top != current["stage"] else logging.DEBUG
        current["stage"] = top
        jlog.log(level, "%s %.0f%%", stage, 100 * fraction, extra={"stage": top})
        if status is not JobStatus.RUNNING:
            raise JobCancelled(job.id)

    output = run_pipeline(inputs, params, on_progress=on_progress)
    if rt.ledger.status(job.id) is not JobStatus.RUNNING:
        raise JobCancelled(job.id)
    for name, data in output.artifacts.items():
        stored = rt.storage.put_bytes(job.id, "artifacts", name, bytes(data))
        rt.ledger.put_artifact(job.id, name, size=stored.size, media_type=stored.media_type,
                               sha256=stored.sha256)
    try:
        rt.ledger.finish(job.id, JobStatus.SUCCEEDED)
    except IllegalTransition as exc:
        raise JobCancelled(job.id) from exc
    jlog.info("job succeeded", extra={"stage": "done"})


def load_inputs(rt: Runtime, job: JobView) -> JobInputs:
    """The job's uploaded files (``job.inputs``: role -> stored name) as ``JobInputs``."""
    names: dict[str, str] = job.inputs.get("files", {})

    def read(role: str) -> bytes | None:
        name = names.get(role)
        return rt.storage.read_bytes(job.id, "inputs", name) if name else None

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


def _fail(rt: Runtime, job_id: str, code: str, message: str) -> None:
    try:
        rt.ledger.finish(job_id, JobStatus.FAILED, error_code=code, error_message=message)
    except IllegalTransition:
        log.info("job already terminal; failure %s not recorded", code, extra={"job_id": job_id})
