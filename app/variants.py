"""Variant jobs: a parent's stored analysis re-built with new parameters.

``POST /v1/jobs/{id}/variants`` with ``{"params": {...}}``: any subset of
``JobParams``; the rest is inherited from the parent. Options that change what
the stages before ``reconstruct`` computed (units, island threshold, target
faces, MAT method) cannot differ from the parent's: the stored analysis would
not match them. The variant reads its inputs and the analysis from the job that
holds them (``inputs.source_job``: the parent, or the parent's own source for a
variant of a variant); nothing is copied.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

from celery import Celery
from fastapi import Request

from app.errors import ApiError
from app.submission import checked_callback, create_once, insert_job
from jobs.keys import KeyView
from jobs.ledger import JobView, new_job_id
from jobs.limits import IdempotencyStore
from jobs.params import InvalidParams, JobParams, validate_params
from jobs.queue import enqueue_reconstruct
from jobs.runtime import Runtime
from jobs.safejson import UnsafeJson, loads
from jobs.settings import Settings
from jobs.states import JobStatus

#: fields of JobParams the stored analysis depends on (ingest, prepare, medial)
ANALYSIS_FIELDS = ("units", "min_island_volume_fraction", "target_faces", "mat_method")
_BODY_FIELDS = {"params", "callback_url"}
#: bytes of a variant's JSON body (a few fields; the limit keeps it off the heap)
MAX_VARIANT_BODY_BYTES = 64 << 10


async def read_variant_body(request: Request) -> bytes:
    """The request body, refused (413) as soon as it passes the limit."""
    declared = request.headers.get("content-length", "")
    if declared.isdigit() and int(declared) > MAX_VARIANT_BODY_BYTES:
        raise _body_too_large()
    chunks, received = [], 0
    async for chunk in request.stream():
        received += len(chunk)
        if received > MAX_VARIANT_BODY_BYTES:
            raise _body_too_large()
        chunks.append(chunk)
    return b"".join(chunks)


def _body_too_large() -> ApiError:
    return ApiError(413, "body_too_large", f"The body exceeds {MAX_VARIANT_BODY_BYTES} bytes.",
                    headers={"Connection": "close"})


def parse_variant_body(raw: bytes) -> tuple[dict[str, Any], str | None]:
    """The ``params`` object and optional ``callback_url`` of the request body."""
    if not raw.strip():
        return {}, None
    try:
        body = loads(raw, max_bytes=MAX_VARIANT_BODY_BYTES)
    except UnsafeJson as exc:
        raise ApiError(422, "invalid_params", f"The body is refused: {exc}.",
                       [{"loc": [], "msg": str(exc)}]) from exc
    if not isinstance(body, dict):
        raise ApiError(422, "invalid_params", 'The body must be a JSON object {"params": {...}}.')
    unknown = sorted(set(body) - _BODY_FIELDS)
    if unknown:
        raise ApiError(422, "invalid_params", f"Unknown body field(s): {', '.join(unknown)} "
                       '(expected {"params": {...}}).')
    params = body.get("params", {})
    if params is None:
        params = {}
    if not isinstance(params, dict):
        raise ApiError(422, "invalid_params", "params must be a JSON object.")
    callback = body.get("callback_url")
    if callback is not None and not isinstance(callback, str):
        raise ApiError(422, "invalid_params", "callback_url must be a string.")
    return params, callback


def variant_params(parent: JobView, changes: dict[str, Any]) -> JobParams:
    """The parent's params with ``changes`` applied; refuses analysis-changing fields."""
    inherited = JobParams.model_validate(parent.params).model_dump(mode="json")
    try:
        changed = validate_params({**inherited, **changes})
    except InvalidParams as exc:
        raise ApiError(422, "invalid_params", exc.message, exc.details) from exc
    merged = changed.model_dump(mode="json")
    fixed = [name for name in ANALYSIS_FIELDS if merged[name] != inherited[name]]
    if fixed:
        raise ApiError(422, "invalid_params", (
            f"{', '.join(fixed)} cannot change in a variant: the parent's stored analysis "
            "(ingest, prepare, medial axis) was computed with the parent's value. "
            "Submit a new job instead."),
            [{"loc": ["params", name], "msg": "differs from the parent job",
              "type": "analysis_field"} for name in fixed])
    return changed


def check_parent(parent: JobView) -> None:
    if parent.status is not JobStatus.SUCCEEDED:
        raise ApiError(409, "parent_not_succeeded", f"Job {parent.id} is "
                       f"{parent.status.value}; a variant needs a job that succeeded.")


def variant_callback(settings: Settings, parent: JobView, requested: str | None,
                     key: KeyView | None = None) -> str | None:
    """The variant's webhook target: the body's ``callback_url``, else the parent's."""
    return checked_callback(settings, (requested or "").strip() or parent.callback_url, key)


def variant_fingerprint(parent_id: str, params: JobParams, callback_url: str | None) -> str:
    text = json.dumps({"variant_of": parent_id, "params": params.model_dump(mode="json"),
                       "callback_url": callback_url}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def submit_variant(runtime: Runtime, celery: Celery, idempotency: IdempotencyStore,
                   parent: JobView, params: JobParams, *, tenant: str | None,
                   callback_url: str | None, idempotency_key: str | None,
                   key_id: str | None = None) -> tuple[JobView, bool]:
    """Create the variant job, or find the one this Idempotency-Key made; (job, created)."""
    return create_once(
        runtime, idempotency, tenant, idempotency_key,
        variant_fingerprint(parent.id, params, callback_url),
        lambda job_id: create_variant(runtime, celery, parent, params, tenant=tenant,
                                      callback_url=callback_url, job_id=job_id,
                                      key_id=key_id))


def create_variant(runtime: Runtime, celery: Celery, parent: JobView, params: JobParams, *,
                   tenant: str | None, callback_url: str | None, job_id: str | None = None,
                   key_id: str | None = None) -> JobView:
    """Insert the variant's row (inputs pointing at the source job) and enqueue it."""
    job_id = job_id or new_job_id()
    source = parent.inputs.get("source_job") or parent.id
    inputs = {"files": dict(parent.inputs.get("files", {})),
              "model_filename": parent.inputs.get("model_filename", "model.stl"),
              "filenames": dict(parent.inputs.get("filenames", {})),
              "source_job": source}
    job = insert_job(runtime, params.model_dump(mode="json"), inputs, job_id=job_id,
                     tenant=tenant, callback_url=callback_url, parent_id=parent.id,
                     key_id=key_id)
    try:
        enqueue_reconstruct(celery, job_id)
    except Exception as exc:
        runtime.ledger.delete(job_id)
        raise ApiError(503, "broker_unavailable",
                       "The job queue is unavailable; try again later.") from exc
    runtime.ledger.set_task_id(job_id, job_id)
    return job
