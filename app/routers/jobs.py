"""``/v1/jobs``: create, list, read, cancel or delete jobs."""

from __future__ import annotations

import logging
from typing import Annotated

from fastapi import APIRouter, Header, Query, Request, Response
from fastapi.concurrency import run_in_threadpool

from app.auth import PrincipalDep, presented_key
from app.deps import CeleryDep, RuntimeDep, load_job
from app.fastpath import job_body, not_modified, status_headers
from app.schemas import JobList, JobOut, job_out
from app.submission import (
    MESH_PARTS,
    TEXT_PARTS,
    callback_for,
    check_idempotency_key,
    submit,
    validate_parts,
)
from app.upload import MultipartUpload
from app.variants import (
    check_parent,
    parse_variant_body,
    read_variant_body,
    submit_variant,
    variant_callback,
    variant_params,
)
from jobs.ledger import JobView
from jobs.queue import enqueue_webhook, revoke
from jobs.states import IllegalTransition, JobStatus

log = logging.getLogger(__name__)
router = APIRouter(prefix="/v1/jobs", tags=["jobs"])
#: larger offsets overflowed SQLite's INTEGER (a 500 found by schemathesis)
MAX_OFFSET = 2**31 - 1

_UPLOAD_DOC = {
    "requestBody": {
        "required": True,
        "content": {"multipart/form-data": {"schema": {
            "type": "object", "required": ["file"],
            "properties": {
                "file": {"type": "string", "format": "binary", "description": "STL"},
                "params": {"type": "string", "description": "JSON object of JobParams"},
                "design_space": {"type": "string", "format": "binary"},
                "non_design": {"type": "string", "format": "binary"},
                "load_case": {"type": "string", "format": "binary", "description": "JSON"},
                "callback_url": {"type": "string", "description": "webhook target (http/https)"},
            },
        }}},
    }
}


@router.post("", status_code=202, response_model=JobOut, openapi_extra=_UPLOAD_DOC)
async def submit_job(
        request: Request, response: Response, runtime: RuntimeDep, celery: CeleryDep,
        caller: PrincipalDep,
        idempotency_key: Annotated[str | None, Header(alias="Idempotency-Key")] = None,
) -> JobOut:
    """Upload an STL (multipart) and queue its reconstruction.

    With an ``Idempotency-Key`` header, a repeat of the same request returns the
    job the first one created (header ``Idempotent-Replayed: true``).
    """
    settings = runtime.settings
    key = check_idempotency_key(idempotency_key)
    with MultipartUpload(settings.upload_tmp_dir, file_parts=set(MESH_PARTS) | {"load_case"},
                         text_parts=set(TEXT_PARTS), max_bytes=settings.max_upload_bytes,
                         part_prefix=request.app.state.staging.part_prefix) as upload:
        parts = await upload.read(request.headers.get("content-type"),
                                  request.headers.get("content-length"), request.stream())
        params = await run_in_threadpool(validate_parts, parts, settings.max_triangles,
                                         request.app.state.validations)
        callback = await run_in_threadpool(callback_for, settings, parts, caller.key)
        job, created = await run_in_threadpool(
            submit, runtime, celery, request.app.state.idempotency, parts, params,
            tenant=caller.tenant, callback_url=callback, idempotency_key=key,
            key_id=caller.key.id if caller.key is not None else None)
    return _accepted(request, response, job, created)


@router.get("", response_model=JobList)
def list_jobs(request: Request, runtime: RuntimeDep, caller: PrincipalDep,
              status: Annotated[JobStatus | None, Query()] = None,
              limit: Annotated[int, Query(ge=1, le=200)] = 50,
              offset: Annotated[int, Query(ge=0, le=MAX_OFFSET)] = 0,
              parent_id: Annotated[str | None, Query(max_length=32)] = None) -> JobList:
    """Jobs newest first; ``next_offset`` is null on the last page; ``parent_id``: only
    the variants of that job."""
    jobs, total = runtime.ledger.list(status=status, limit=limit, offset=offset,
                                       tenant=caller.tenant, parent_id=parent_id)
    next_offset = offset + len(jobs) if offset + len(jobs) < total else None
    return JobList(items=[job_out(request, j) for j in jobs], total=total, limit=limit,
                   offset=offset, next_offset=next_offset)


_VARIANT_DOC = {
    "requestBody": {
        "required": False,
        "content": {"application/json": {"schema": {
            "type": "object",
            "properties": {
                "params": {"type": "object", "description": (
                    "any subset of JobParams (thickness_scale, strategy, fea_order, "
                    "fea_element_size_mm ...); the rest is inherited from the parent; "
                    "units, min_island_volume_fraction, target_faces and mat_method "
                    "cannot differ from the parent's")},
                "callback_url": {"type": "string",
                                 "description": "webhook target (default: the parent's)"},
            },
        }}},
    }
}


@router.post("/{job_id}/variants", status_code=202, response_model=JobOut,
             openapi_extra=_VARIANT_DOC)
async def submit_variant_job(
        job_id: str, request: Request, response: Response, runtime: RuntimeDep,
        celery: CeleryDep, caller: PrincipalDep,
        idempotency_key: Annotated[str | None, Header(alias="Idempotency-Key")] = None,
) -> JobOut:
    """Queue a variant of a succeeded job: reconstruct → export → verify again from the
    parent's stored analysis with new parameters (e.g. ``thickness_scale``).

    404 ``job_not_found``, 409 ``parent_not_succeeded``, 422 ``invalid_params``;
    ``Idempotency-Key`` as on ``POST /v1/jobs``.
    """
    key = check_idempotency_key(idempotency_key)
    raw = await read_variant_body(request)
    parent = await run_in_threadpool(load_job, runtime, job_id, caller.tenant)
    changes, requested_callback = parse_variant_body(raw)
    check_parent(parent)
    params = variant_params(parent, changes)
    callback = variant_callback(runtime.settings, parent, requested_callback, caller.key)
    job, created = await run_in_threadpool(
        submit_variant, runtime, celery, request.app.state.idempotency, parent, params,
        tenant=caller.tenant, callback_url=callback, idempotency_key=key,
        key_id=caller.key.id if caller.key is not None else None)
    return _accepted(request, response, job, created)


def _accepted(request: Request, response: Response, job: JobView, created: bool) -> JobOut:
    """A 202's headers (Location; Idempotent-Replayed on a replay) and the job JSON."""
    response.headers["Location"] = str(request.url_for("get_job", job_id=job.id))
    if not created:
        response.headers["Idempotent-Replayed"] = "true"
    return job_out(request, job)


@router.get("/{job_id}", response_model=JobOut, name="get_job",
            responses={304: {"description": "Not modified: the If-None-Match ETag is current"}})
async def get_job(job_id: str, request: Request,
                  if_none_match: Annotated[str | None, Header()] = None) -> Response:
    """The job JSON with a strong ``ETag``; ``If-None-Match`` with the current one: 304.

    The status poll: a GET is answered by :func:`app.fastpath.answer_status_poll` before
    FastAPI's stack (:class:`app.main.To2cadApi`), with the same body and headers; this
    route documents it and answers what the fast path leaves to the app.
    """
    body = await run_in_threadpool(job_body, request, presented_key(request), job_id)
    headers = status_headers(body)
    if not_modified(headers["ETag"], if_none_match):
        return Response(status_code=304, headers=headers)
    return Response(body, media_type="application/json", headers=headers)


@router.delete("/{job_id}", response_model=JobOut, responses={204: {"description": "Deleted"}})
def delete_job(job_id: str, request: Request, runtime: RuntimeDep, celery: CeleryDep,
               caller: PrincipalDep) -> JobOut | Response:
    """Cancel a queued/running job (200, the cancelled job) or delete a finished one (204)."""
    job = load_job(runtime, job_id, caller.tenant)
    if not job.status.is_terminal:
        try:
            job = runtime.ledger.cancel(job_id)
        except IllegalTransition:
            job = load_job(runtime, job_id, caller.tenant)  # finished meanwhile: delete it
        else:
            try:
                revoke(celery, job.task_id or job_id)
            except Exception as exc:  # the worker still stops at its next progress report
                log.warning("revoke failed: %s", exc, extra={"job_id": job_id})
            if job.callback_url:
                try:
                    enqueue_webhook(celery, job_id)
                except Exception as exc:
                    log.error("webhook enqueue failed: %s", exc, extra={"job_id": job_id})
            return job_out(request, job)
    runtime.storage.delete_job(job_id)
    runtime.ledger.delete(job_id)
    return Response(status_code=204)

