"""The OpenAPI document as the API really behaves: its error body, every route's 4xx/5xx
answers with their ``error.code`` values, and the ``params`` part as a schema.

FastAPI documents a 422 with its own validation-error schema on every route and
nothing else; our errors are all ``{"error": {"code", "message", "details"?}}``
(:mod:`app.errors`) with stable codes. :data:`ERROR_CODES` is the one table of
those codes (``docs/architecture.md`` has the same with more words);
:data:`ROUTE_ERRORS` says which a route can answer. ``tests/unit/app/test_openapi.py``
checks both against the codes raised in ``app/`` and the pipeline's input codes.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from pydantic import BaseModel, Field

from jobs.params import JobParams

#: code -> (HTTP status, when)
ERROR_CODES: dict[str, tuple[int, str]] = {
    # any /v1 route
    "missing_api_key": (401, "keys exist (or TO2CAD_REQUIRE_AUTH) and none was sent"),
    "invalid_api_key": (401, "the key is unknown or the header is not 'Bearer <key>'"),
    "api_key_revoked": (403, "the key was revoked"),
    "rate_limited": (429, "the key's request budget for the window is spent (Retry-After)"),
    "invalid_request": (422, "a malformed query parameter, header or body (details list them)"),
    "nul_in_text": (422, "a NUL character in a query parameter, header or form field"),
    "database_unavailable": (503, "the job ledger is unreachable (Retry-After)"),
    "internal_error": (500, "a bug (logged with its traceback)"),
    # one job
    "job_not_found": (404, "no job with this id (or it belongs to another tenant)"),
    "artifact_not_found": (404, "the job has no artifact of this name (yet)"),
    "storage_unavailable": (503, "the file store (S3) is unreachable (Retry-After)"),
    # submissions
    "bad_request": (400, "an unreadable multipart body or Content-Length"),
    "unsupported_media_type": (415, "the body is not multipart/form-data"),
    "upload_too_large": (413, "the body exceeds TO2CAD_MAX_UPLOAD_MB"),
    "body_too_large": (413, "a variant body above its size limit"),
    "missing_file": (422, "no 'file' part"),
    "unexpected_part": (422, "a part other than file, params, design_space, non_design, "
                             "load_case, callback_url"),
    "duplicate_part": (422, "the same part twice"),
    "invalid_params": (422, "params is not a JSON object of JobParams (details list the "
                            "fields)"),
    "invalid_load_case": (422, "load_case is not a JSON object"),
    "invalid_callback_url": (422, "callback_url is no http(s) URL the service may call"),
    "webhooks_not_configured": (422, "a callback_url while the service has no webhook "
                                     "secret"),
    "idempotency_key_reused": (409, "the Idempotency-Key came with another request"),
    "idempotency_key_in_use": (409, "the first request with this Idempotency-Key is still "
                                    "running"),
    "too_many_active_jobs": (429, "the tenant has TO2CAD_MAX_ACTIVE_JOBS_PER_TENANT queued or "
                                  "running jobs (Retry-After)"),
    "too_many_validations": (429, "every upload-validation slot is busy (Retry-After)"),
    "broker_unavailable": (503, "the job could not be queued; nothing was kept"),
    "parent_not_succeeded": (409, "a variant of a job that has not succeeded"),
    "not_ready": (503, "/readyz: the database, the broker or the storage is unusable"),
    "not_found": (404, "no such route or static file"),
    "malformed_http": (400, "the HTTP server could not parse the request (bad Content-Length, "
                            "broken chunked framing, NUL or non-UTF-8 bytes in the request "
                            "line or a header); the connection is closed"),
    "method_not_allowed": (405, "the route does not take this method"),
    # the mesh checks at the door (pipeline.ingest.stl), for file, design_space, non_design
    "unsupported_format": (415, "the file is no STL (binary or ASCII)"),
    "empty_file": (422, "the file is empty"),
    "truncated_stl": (422, "a binary STL shorter than its header announces"),
    "triangle_count_mismatch": (422, "a binary STL longer than its header announces"),
    "malformed_ascii_stl": (422, "text that starts like an ASCII STL but is not one"),
    "too_many_triangles": (422, "more triangles than TO2CAD_MAX_TRIANGLES"),
    "no_triangles": (422, "an STL without a triangle"),
    "non_finite_coordinates": (422, "NaN or infinite coordinates"),
    "degenerate_mesh": (422, "every face degenerate, or the mesh encloses no volume (flat)"),
}

_EVERY_V1 = ("missing_api_key", "invalid_api_key", "api_key_revoked", "rate_limited",
             "invalid_request", "nul_in_text", "database_unavailable", "internal_error")
_STL = ("unsupported_format", "empty_file", "truncated_stl", "triangle_count_mismatch",
        "malformed_ascii_stl", "too_many_triangles", "no_triangles", "non_finite_coordinates",
        "degenerate_mesh")
_ONE_JOB = ("job_not_found",)

#: (method, path) -> the codes its answers may carry (besides those of every /v1 route)
ROUTE_ERRORS: dict[tuple[str, str], tuple[str, ...]] = {
    ("post", "/v1/jobs"): (
        "bad_request", "unsupported_media_type", "upload_too_large", "missing_file",
        "unexpected_part", "duplicate_part", "invalid_params", "invalid_load_case",
        "invalid_callback_url", "webhooks_not_configured", "idempotency_key_reused",
        "idempotency_key_in_use", "too_many_active_jobs", "too_many_validations",
        "broker_unavailable", "storage_unavailable", *_STL),
    ("get", "/v1/jobs"): (),
    ("get", "/v1/jobs/{job_id}"): _ONE_JOB,
    ("delete", "/v1/jobs/{job_id}"): _ONE_JOB,
    ("post", "/v1/jobs/{job_id}/variants"): (
        *_ONE_JOB, "body_too_large", "invalid_params", "invalid_callback_url",
        "webhooks_not_configured", "parent_not_succeeded", "idempotency_key_reused",
        "idempotency_key_in_use", "too_many_active_jobs", "broker_unavailable"),
    ("get", "/v1/jobs/{job_id}/artifacts"): _ONE_JOB,
    ("get", "/v1/jobs/{job_id}/artifacts/{name}"): (*_ONE_JOB, "artifact_not_found",
                                                    "storage_unavailable"),
    ("get", "/v1/jobs/{job_id}/events"): _ONE_JOB,
}
#: routes outside /v1 that answer errors of their own
OTHER_ROUTE_ERRORS: dict[tuple[str, str], tuple[str, ...]] = {
    ("get", "/readyz"): ("not_ready",),
}


class ErrorDetail(BaseModel):
    code: str = Field(description="Stable, machine-readable; see the list of this response.")
    message: str = Field(description="For people; may change between releases.")
    details: list[Any] | None = Field(
        default=None, description="Per-field problems (invalid_request, invalid_params) or "
                                  "per-check results (not_ready).")


class ErrorOut(BaseModel):
    """Every error of the API has this body."""

    error: ErrorDetail


def codes_of(method: str, path: str) -> tuple[str, ...]:
    """Every code an answer of this route may carry."""
    key = (method, path)
    if key in OTHER_ROUTE_ERRORS:
        return OTHER_ROUTE_ERRORS[key]
    return (*ROUTE_ERRORS.get(key, ()), *(_EVERY_V1 if path.startswith("/v1/") else ()))


def install_openapi(app: FastAPI) -> None:
    """Replace ``app.openapi`` by FastAPI's document with the error answers added."""

    def build() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = get_openapi(title=app.title, version=app.version, summary=app.summary,
                                 routes=app.routes)
            _document(schema)
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = build  # type: ignore[method-assign]


def _document(schema: dict[str, Any]) -> None:
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    components["ErrorOut"] = ErrorOut.model_json_schema(ref_template="#/components/schemas/"
                                                                     "{model}")
    components.update(components["ErrorOut"].pop("$defs", {}))
    components["JobParams"] = JobParams.model_json_schema(ref_template="#/components/"
                                                                       "schemas/{model}")
    components.update(components["JobParams"].pop("$defs", {}))
    for name in ("HTTPValidationError", "ValidationError"):
        components.pop(name, None)  # FastAPI's own 422 body: never sent by this API
    for path, item in schema.get("paths", {}).items():
        for method, operation in item.items():
            responses = operation.setdefault("responses", {})
            responses.pop("422", None)
            by_status: dict[int, list[str]] = {}
            for code in codes_of(method, path):
                by_status.setdefault(ERROR_CODES[code][0], []).append(code)
            for status, codes in sorted(by_status.items()):
                lines = "\n".join(f"- `{c}`: {ERROR_CODES[c][1]}" for c in codes)
                responses[str(status)] = {
                    "description": f"error.code is one of:\n\n{lines}",
                    "content": {"application/json": {
                        "schema": {"$ref": "#/components/schemas/ErrorOut"}}}}
    upload = (schema["paths"].get("/v1/jobs", {}).get("post", {}).get("requestBody", {})
              .get("content", {}).get("multipart/form-data", {}).get("schema", {}))
    if "params" in upload.get("properties", {}):
        upload["properties"]["params"].update({
            "contentMediaType": "application/json",
            "contentSchema": {"$ref": "#/components/schemas/JobParams"},
            "description": "JSON text of a JobParams object (every field optional; the "
                           "defaults are the pipeline's)"})
