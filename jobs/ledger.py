"""The job ledger: job rows, their artifacts and stage timings.

Every state change is a conditional ``UPDATE ... WHERE status IN (...)`` so a
cancel racing a worker's finish is decided by the database, not by whoever
read last. Reads return frozen snapshots (:class:`JobView`), never live ORM
objects, so callers cannot lazy-load across processes or sessions.
"""

from __future__ import annotations

import builtins
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

from sqlalchemy import Connection, Engine, bindparam, delete, func, or_, select, text, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, selectinload, sessionmaker

from jobs.db import connected
from jobs.models import STAGE_LABEL_MAX, Artifact, Job, StageEvent, WebhookDelivery, utcnow
from jobs.states import ALLOWED_PREDECESSORS, IllegalTransition, JobStatus

#: a job's stored warnings: at most this many sentences of at most this many characters
WARNINGS_MAX = 50
WARNING_MAX_CHARS = 2000


@dataclass(frozen=True)
class ArtifactView:
    name: str
    size: int
    media_type: str
    sha256: str
    created_at: datetime


@dataclass(frozen=True)
class StageView:
    stage: str
    started_at: datetime
    finished_at: datetime | None
    seconds: float | None


@dataclass(frozen=True)
class DeliveryView:
    attempt: int
    url: str
    at: datetime
    status_code: int | None
    error: str | None
    seconds: float | None

    @property
    def ok(self) -> bool:
        return self.status_code is not None and 200 <= self.status_code < 300


@dataclass(frozen=True)
class JobView:
    id: str
    status: JobStatus
    stage: str | None
    fraction: float
    error_code: str | None
    error_message: str | None
    params: dict[str, Any]
    inputs: dict[str, Any]
    task_id: str | None
    worker: str | None
    attempts: int
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    artifacts: tuple[ArtifactView, ...] = field(default=())
    stages: tuple[StageView, ...] = field(default=())
    tenant: str | None = None
    callback_url: str | None = None
    heartbeat_at: datetime | None = None
    requeues: int = 0
    deliveries: tuple[DeliveryView, ...] = field(default=())
    parent_id: str | None = None
    #: the API key that submitted the job (None: submitted without keys)
    key_id: str | None = None
    #: the pipeline's warnings of the current attempt (report.json's ``warnings``)
    warnings: tuple[str, ...] = field(default=())


@dataclass(frozen=True)
class Holder:
    """What a supervisor needs of a job: its status, which attempt and process hold it,
    and when it last changed (a progress report, a state change)."""

    status: JobStatus
    attempts: int
    worker: str | None
    stage: str | None
    updated_at: datetime


class ActiveLimitReached(Exception):
    """The tenant already has ``limit`` queued or running jobs; nothing was inserted."""

    def __init__(self, limit: int) -> None:
        super().__init__(limit)
        self.limit = limit


class AnyTenant:
    """Marker: a ledger query over every tenant's jobs."""


ANY_TENANT = AnyTenant()

DONE_STAGE = "done"


def stage_name(stage: str) -> str:
    """The stage part of a progress label: ``"export: gmsh"`` -> ``"export"``."""
    return stage.split(":", 1)[0].strip()


def _no_nul(text: str | None) -> str | None:
    """A text the service itself writes (an error message, a progress label) with any
    NUL shown as ``\\0``: the engine refuses NUL (jobs.db), which is for client input."""
    return text.replace("\0", "\\0") if text is not None else None


def new_job_id() -> str:
    return uuid.uuid4().hex


def _view(job: Any, artifacts: Sequence[Any] | None = None,
          stage_events: Sequence[Any] | None = None,
          deliveries: Sequence[Any] | None = None) -> JobView:
    """A snapshot of ``job`` (an ORM ``Job``, or a Core row of ``jobs`` with its child
    rows passed alongside: the same attribute names)."""
    artifacts = job.artifacts if artifacts is None else artifacts
    stage_events = job.stage_events if stage_events is None else stage_events
    deliveries = job.deliveries if deliveries is None else deliveries
    latest = [e for e in stage_events if e.attempt == job.attempts]
    return JobView(
        id=job.id, status=JobStatus(job.status), stage=job.stage, fraction=job.fraction,
        error_code=job.error_code, error_message=job.error_message,
        params=dict(job.params or {}), inputs=dict(job.inputs or {}), task_id=job.task_id,
        worker=job.worker, attempts=job.attempts, created_at=job.created_at,
        started_at=job.started_at,
        finished_at=job.finished_at,
        artifacts=tuple(
            ArtifactView(a.name, a.size, a.media_type, a.sha256, a.created_at)
            for a in artifacts
        ),
        stages=tuple(StageView(e.stage, e.started_at, e.finished_at, e.seconds) for e in latest),
        tenant=job.tenant, callback_url=job.callback_url, heartbeat_at=job.heartbeat_at,
        requeues=job.requeues or 0,
        deliveries=tuple(DeliveryView(d.attempt, d.url, d.at, d.status_code, d.error, d.seconds)
                         for d in deliveries),
        parent_id=job.parent_id, key_id=job.key_id, warnings=tuple(job.warnings or ()),
    )


class Ledger:
    """Job bookkeeping over one SQLAlchemy engine (SQLite or PostgreSQL)."""

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self._sessions = sessionmaker(engine, expire_on_commit=False)

    @contextmanager
    def _session(self) -> Iterator[Session]:
        with self._sessions() as session, session.begin():
            yield session

    def ping(self) -> None:
        """Raise if the database cannot answer a trivial query."""
        with self.engine.connect() as connection:
            connection.execute(text("SELECT 1"))

    # -- reads -------------------------------------------------------------

    def get(self, job_id: str, *, connection: Connection | None = None) -> JobView | None:
        """The job with its artifacts, current stages and deliveries (Core queries: the
        ORM's identity map and loader strategies cost 2.7 ms here, the rows 0.3 ms)."""
        with connected(self.engine, connection) as connection:
            job = connection.execute(_JOB_BY_ID, {"id": job_id}).first()
            if job is None:
                return None
            artifacts = connection.execute(_ARTIFACTS_OF, {"id": job_id}).all()
            stages = (connection.execute(_STAGES_OF, {"id": job_id, "attempt": job.attempts})
                      .all() if job.attempts else [])
            deliveries = (connection.execute(_DELIVERIES_OF, {"id": job_id}).all()
                          if job.callback_url else [])
            return _view(job, artifacts, stages, deliveries)

    def status(self, job_id: str) -> JobStatus | None:
        with self._session() as session:
            value = session.scalar(select(Job.status).where(Job.id == job_id))
            return JobStatus(value) if value is not None else None

    def list(
        self, *, status: JobStatus | None = None, limit: int = 50, offset: int = 0,
        tenant: str | None | AnyTenant = ANY_TENANT, parent_id: str | None = None,
    ) -> tuple[list[JobView], int]:
        """Jobs newest first, and the total count matching ``status``.

        ``tenant``: only that tenant's jobs (None: jobs submitted without a key;
        ``ANY_TENANT``: every job, for the service's own maintenance).
        ``parent_id``: only the variants of that job.
        """
        with self._session() as session:
            query = select(Job).options(*_LOAD_ALL)
            count = select(func.count()).select_from(Job)
            if not isinstance(tenant, AnyTenant):
                query = query.where(Job.tenant.is_(None) if tenant is None
                                    else Job.tenant == tenant)
                count = count.where(Job.tenant.is_(None) if tenant is None
                                    else Job.tenant == tenant)
            if status is not None:
                query = query.where(Job.status == status.value)
                count = count.where(Job.status == status.value)
            if parent_id is not None:
                query = query.where(Job.parent_id == parent_id)
                count = count.where(Job.parent_id == parent_id)
            query = query.order_by(Job.created_at.desc(), Job.id.desc()).limit(limit).offset(offset)
            jobs = [_view(j) for j in session.scalars(query)]
            return jobs, int(session.scalar(count) or 0)

    def count_active(self, tenant: str | None) -> int:
        """Queued or running jobs of ``tenant``."""
        with self._session() as session:
            return int(session.scalar(_active_count(tenant)) or 0)

    def count_by_status(self) -> dict[str, int]:
        with self._session() as session:
            rows = session.execute(select(Job.status, func.count()).group_by(Job.status))
            return {str(status): int(n) for status, n in rows}

    # -- lifecycle ---------------------------------------------------------

    def create(self, params: dict[str, Any], inputs: dict[str, Any], *, job_id: str | None = None,
               tenant: str | None = None, callback_url: str | None = None,
               parent_id: str | None = None, active_limit: int = 0,
               key_id: str | None = None) -> JobView:
        """Insert a queued job; with ``active_limit`` only if the tenant then has at most
        that many queued or running jobs, else :class:`ActiveLimitReached`.

        The count and the insert are one transaction that concurrent creators of the
        tenant pass one at a time: on PostgreSQL behind a transaction-scoped advisory
        lock on the tenant, on SQLite behind the write lock the insert takes first (the
        count after it sees every committed job and this one). So N simultaneous
        requests against a limit k create exactly k jobs, in any number of processes.
        """
        now = utcnow()
        job = Job(
            id=job_id or new_job_id(), status=JobStatus.QUEUED.value, stage=None, fraction=0.0,
            params=params, inputs=inputs, attempts=0, created_at=now, updated_at=now,
            tenant=tenant, callback_url=callback_url, requeues=0, parent_id=parent_id,
            key_id=key_id,
        )
        with self._session() as session:
            if active_limit and self.engine.dialect.name == "postgresql":
                session.execute(_LOCK_TENANT, {"tenant": tenant or ""})
            session.add(job)
            if active_limit:
                session.flush()
                active = session.scalar(_active_count(tenant))
                if int(active or 0) > active_limit:
                    raise ActiveLimitReached(active_limit)
        return self.get(job.id)  # type: ignore[return-value]

    def set_task_id(self, job_id: str, task_id: str) -> None:
        with self._session() as session:
            session.execute(update(Job).where(Job.id == job_id).values(task_id=task_id))

    def start_attempt(self, job_id: str, *, worker: str | None = None,
                      stale_before: datetime | None = None) -> JobView:
        """queued|running -> running, a new attempt with fresh progress.

        ``stale_before``: claim the job only if it is queued, or running with no
        heartbeat since then (its holder is gone); otherwise raise
        :class:`IllegalTransition`. One conditional ``UPDATE``, so of two deliveries
        of one job racing here exactly one wins. The returned ``attempts`` is the
        winner's fencing token: :meth:`record_progress`, :meth:`heartbeat` and
        :meth:`finish` given ``attempt=`` write nothing once another attempt started.
        """
        now = utcnow()
        claim = []
        if stale_before is not None:
            claim = [or_(Job.status == JobStatus.QUEUED.value, Job.heartbeat_at.is_(None),
                         Job.heartbeat_at < stale_before)]
        with self._session() as session:
            self._transition(
                session, job_id, JobStatus.RUNNING, *claim,
                attempts=Job.attempts + 1, started_at=now, stage=None, fraction=0.0,
                worker=worker, heartbeat_at=now, warnings=None,
            )
        return self.get(job_id)  # type: ignore[return-value]

    def record_progress(self, job_id: str, stage: str, fraction: float, *,
                        attempt: int | None = None) -> JobStatus | None:
        """Store progress of a running job; returns the job's status afterwards (None if
        the job is gone, or ``attempt`` is given and another attempt holds the job).

        ``stage`` is a pipeline stage, optionally with a sub-step
        (``"prepare: decimate"``); a change of the stage part closes the
        previous stage's timing and opens the next. Nothing is written unless
        the job is running (a cancelled job keeps its final state), which the
        caller sees in the returned status.
        """
        fraction = min(max(float(fraction), 0.0), 1.0)
        stage = (_no_nul(stage) or "")[:STAGE_LABEL_MAX]
        now = utcnow()
        with self._session() as session:
            job = session.get(Job, job_id, with_for_update=True)
            if job is None or (attempt is not None and job.attempts != attempt):
                return None
            if job.status != JobStatus.RUNNING.value:
                return JobStatus(job.status)
            top = stage_name(stage)
            if job.stage is None or stage_name(job.stage) != top:
                _close_open_stages(session, job_id, now)
                if top != DONE_STAGE:
                    session.add(StageEvent(job_id=job_id, attempt=job.attempts, stage=top,
                                           started_at=now))
            job.stage, job.fraction, job.updated_at = stage, fraction, now
            job.heartbeat_at = now
            return JobStatus.RUNNING

    def add_warning(self, job_id: str, text: str, *, attempt: int | None = None) -> None:
        """Append one of the pipeline's warnings to the running job's list (a repeated
        sentence once; at most ``WARNINGS_MAX``); nothing is written unless the job is
        running and, with ``attempt``, held by that attempt."""
        text = (_no_nul(text) or "")[:WARNING_MAX_CHARS]
        with self._session() as session:
            job = session.get(Job, job_id, with_for_update=True)
            if job is None or not _held(job, attempt):
                return
            warnings = list(job.warnings or ())
            if text and text not in warnings and len(warnings) < WARNINGS_MAX:
                job.warnings = [*warnings, text]  # a new list: the JSON column sees it
                job.updated_at = utcnow()

    def heartbeat(self, job_id: str, *, worker: str | None = None,
                  attempt: int | None = None) -> bool:
        """Record a sign of life of the running attempt; False if the job is not running
        (or ``worker`` / ``attempt`` no longer holds it)."""
        query = update(Job).where(Job.id == job_id, Job.status == JobStatus.RUNNING.value)
        if worker is not None:
            query = query.where(Job.worker == worker)
        if attempt is not None:
            query = query.where(Job.attempts == attempt)
        with self._session() as session:
            result = session.execute(query.values(heartbeat_at=utcnow()))
            return bool(result.rowcount)  # type: ignore[attr-defined]

    def clear_heartbeat(self, job_id: str) -> None:
        """The current attempt gave the job up (a retry follows): no live holder."""
        with self._session() as session:
            session.execute(update(Job).where(Job.id == job_id).values(heartbeat_at=None))

    def stale_jobs(self, cutoff: datetime, *, limit: int = 100) -> builtins.list[JobView]:
        """Running jobs whose last heartbeat (and last re-enqueue) is older than ``cutoff``."""
        with self._session() as session:
            query = (select(Job).options(*_LOAD_ALL)
                     .where(Job.status == JobStatus.RUNNING.value,
                            func.coalesce(Job.heartbeat_at, Job.updated_at) < cutoff,
                            Job.updated_at < cutoff)
                     .order_by(Job.updated_at).limit(limit))
            return [_view(j) for j in session.scalars(query)]

    def queued_before(self, cutoff: datetime, *, limit: int = 100) -> builtins.list[JobView]:
        """Queued jobs not touched since ``cutoff`` (created or last re-enqueued)."""
        with self._session() as session:
            query = (select(Job).options(*_LOAD_ALL)
                     .where(Job.status == JobStatus.QUEUED.value, Job.updated_at < cutoff)
                     .order_by(Job.updated_at).limit(limit))
            return [_view(j) for j in session.scalars(query)]

    def claim_requeue(self, job_id: str, cutoff: datetime) -> bool:
        """Count a watchdog re-enqueue, unless another process claimed the job since
        ``cutoff`` (so several watchdogs never re-enqueue one job twice)."""
        now = utcnow()
        with self._session() as session:
            result = session.execute(
                update(Job).where(
                    Job.id == job_id,
                    Job.status.in_([JobStatus.QUEUED.value, JobStatus.RUNNING.value]),
                    func.coalesce(Job.heartbeat_at, Job.updated_at) < cutoff,
                    Job.updated_at < cutoff)
                .values(requeues=Job.requeues + 1, updated_at=now))
            return bool(result.rowcount)  # type: ignore[attr-defined]

    def requeue_stale(self, job_id: str, cutoff: datetime) -> bool:
        """running -> queued for a job whose heartbeat (and last progress) is older than
        ``cutoff``, counted in ``requeues``; False if it beat meanwhile or another
        process re-queued it first."""
        now = utcnow()
        with self._session() as session:
            result = session.execute(
                update(Job).where(
                    Job.id == job_id, Job.status == JobStatus.RUNNING.value,
                    func.coalesce(Job.heartbeat_at, Job.updated_at) < cutoff,
                    Job.updated_at < cutoff)
                .values(status=JobStatus.QUEUED.value, requeues=Job.requeues + 1,
                        worker=None, heartbeat_at=None, updated_at=now))
            return bool(result.rowcount)  # type: ignore[attr-defined]

    def holders(self, job_ids: Sequence[str]) -> dict[str, Holder]:
        """Who holds each of ``job_ids`` now (jobs not in the ledger are left out)."""
        if not job_ids:
            return {}
        with self._session() as session:
            rows = session.execute(
                select(Job.id, Job.status, Job.attempts, Job.worker, Job.stage, Job.updated_at)
                .where(Job.id.in_(list(job_ids))))
            return {r.id: Holder(JobStatus(r.status), r.attempts, r.worker, r.stage,
                                 r.updated_at) for r in rows}

    def finish(self, job_id: str, status: JobStatus, *, error_code: str | None = None,
               error_message: str | None = None, attempt: int | None = None) -> JobView:
        """running (or queued, for failures) -> a terminal state; with ``attempt``, only
        while that attempt holds the job (else :class:`IllegalTransition`)."""
        if not status.is_terminal:
            raise ValueError(f"{status} is not a terminal state")
        now = utcnow()
        values: dict[str, Any] = dict(finished_at=now, error_code=_no_nul(error_code),
                                      error_message=_no_nul(error_message))
        if status is JobStatus.SUCCEEDED:
            values["fraction"] = 1.0
        fence = [Job.attempts == attempt] if attempt is not None else []
        with self._session() as session:
            self._transition(session, job_id, status, *fence, **values)
            _close_open_stages(session, job_id, now)
        return self.get(job_id)  # type: ignore[return-value]

    def cancel(self, job_id: str) -> JobView:
        return self.finish(job_id, JobStatus.CANCELLED, error_code="cancelled",
                           error_message="The job was cancelled.")

    def delete(self, job_id: str) -> bool:
        with self._session() as session:
            session.execute(delete(WebhookDelivery).where(WebhookDelivery.job_id == job_id))
            session.execute(delete(StageEvent).where(StageEvent.job_id == job_id))
            session.execute(delete(Artifact).where(Artifact.job_id == job_id))
            result = session.execute(delete(Job).where(Job.id == job_id))
            return bool(result.rowcount)  # type: ignore[attr-defined]

    def _transition(self, session: Session, job_id: str, new: JobStatus, *conditions: Any,
                    **values: Any) -> None:
        allowed = [s.value for s in ALLOWED_PREDECESSORS[new]]
        result = session.execute(
            update(Job).where(Job.id == job_id, Job.status.in_(allowed), *conditions)
            .values(status=new.value, updated_at=utcnow(), **values)
        )
        if result.rowcount != 1:  # type: ignore[attr-defined]
            current = session.scalar(select(Job.status).where(Job.id == job_id))
            raise IllegalTransition(job_id, current, new)

    # -- artifacts ---------------------------------------------------------

    def put_artifact(self, job_id: str, name: str, *, size: int, media_type: str, sha256: str,
                     attempt: int | None = None) -> bool:
        """Record an artifact; a second call for the same name replaces the row. With
        ``attempt``: only while that attempt holds the running job (False and nothing
        written otherwise: a stale attempt cannot relist the live one's files)."""
        for _ in range(3):
            try:
                with self._session() as session:
                    if attempt is not None:
                        if not _held(session.get(Job, job_id, with_for_update=True), attempt):
                            return False
                    row = session.scalar(
                        select(Artifact).where(Artifact.job_id == job_id, Artifact.name == name)
                    )
                    if row is None:
                        row = Artifact(job_id=job_id, name=name)
                        session.add(row)
                    row.size, row.media_type, row.sha256 = size, media_type, sha256
                    row.created_at = utcnow()
                return True
            except IntegrityError:
                continue  # a concurrent insert of the same name won; update it instead
        raise RuntimeError(f"could not record artifact {name} of job {job_id}")

    def record_delivery(self, job_id: str, attempt: int, url: str, *, status_code: int | None,
                        error: str | None, seconds: float) -> None:
        with self._session() as session:
            if session.get(Job, job_id) is None:
                return  # deleted meanwhile
            session.add(WebhookDelivery(job_id=job_id, attempt=attempt, url=url, at=utcnow(),
                                        status_code=status_code, error=_no_nul(error),
                                        seconds=seconds))

    def delete_artifacts(self, job_id: str) -> None:
        with self._session() as session:
            session.execute(delete(Artifact).where(Artifact.job_id == job_id))


_LOAD_ALL = (selectinload(Job.artifacts), selectinload(Job.stage_events),
             selectinload(Job.deliveries))
#: serialises job creation per tenant on PostgreSQL (key: a namespace and the tenant's hash)
_LOCK_TENANT = text("SELECT pg_advisory_xact_lock(720217, hashtext(:tenant))")


def _active_count(tenant: str | None) -> Any:
    return select(func.count()).select_from(Job).where(
        Job.status.in_([JobStatus.QUEUED.value, JobStatus.RUNNING.value]),
        Job.tenant.is_(None) if tenant is None else Job.tenant == tenant)


_JOBS, _ARTIFACTS = Job.__table__, Artifact.__table__
_STAGE_EVENTS, _DELIVERIES = StageEvent.__table__, WebhookDelivery.__table__
_JOB_BY_ID = select(_JOBS).where(_JOBS.c.id == bindparam("id"))
_ARTIFACTS_OF = (select(_ARTIFACTS).where(_ARTIFACTS.c.job_id == bindparam("id"))
                 .order_by(_ARTIFACTS.c.name))
_STAGES_OF = (select(_STAGE_EVENTS).where(_STAGE_EVENTS.c.job_id == bindparam("id"),
                                          _STAGE_EVENTS.c.attempt == bindparam("attempt"))
              .order_by(_STAGE_EVENTS.c.id))
_DELIVERIES_OF = (select(_DELIVERIES).where(_DELIVERIES.c.job_id == bindparam("id"))
                  .order_by(_DELIVERIES.c.id))


def _held(job: Job | None, attempt: int | None) -> bool:
    """Whether ``job`` (a locked row, or None: gone) is running and, with ``attempt``,
    held by that attempt (the fencing token)."""
    return job is not None and job.status == JobStatus.RUNNING.value \
        and (attempt is None or job.attempts == attempt)


def _close_open_stages(session: Session, job_id: str, now: datetime) -> None:
    for event in session.scalars(
        select(StageEvent).where(StageEvent.job_id == job_id, StageEvent.finished_at.is_(None))
    ):
        event.finished_at = now
        event.seconds = max((now - event.started_at).total_seconds(), 0.0)
