"""Dependencies: the runtime built at start-up, as ``Annotated`` aliases."""

from __future__ import annotations

from typing import Annotated

from celery import Celery
from fastapi import Depends, Request
from sqlalchemy import Connection

from app.errors import ApiError
from jobs.ledger import JobView
from jobs.runtime import Runtime
from jobs.storage import UnsafeName, check_job_id


def _runtime(request: Request) -> Runtime:
    return request.app.state.runtime  # type: ignore[no-any-return]


def _celery(request: Request) -> Celery:
    return request.app.state.celery  # type: ignore[no-any-return]


RuntimeDep = Annotated[Runtime, Depends(_runtime)]
CeleryDep = Annotated[Celery, Depends(_celery)]


def load_job(runtime: Runtime, job_id: str, tenant: str | None, *,
             connection: Connection | None = None) -> JobView:
    """The job of ``tenant``, or 404 ``job_not_found`` (also for another tenant's job
    and for ids that cannot be ours: a tenant cannot tell them apart)."""
    try:
        check_job_id(job_id)
    except UnsafeName:
        raise ApiError(404, "job_not_found", f"No job {job_id!r}.") from None
    job = runtime.ledger.get(job_id, connection=connection)
    if job is None or job.tenant != tenant:
        raise ApiError(404, "job_not_found", f"No job {job_id!r}.")
    return job
