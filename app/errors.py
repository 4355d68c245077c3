"""The API's error model: every error body is ``{"error": {"code", "message"[, "details"]}}``.

Handlers cover our own :class:`ApiError`, the pipeline's ``InvalidInput`` (the
STL sniffing at the door), FastAPI's own 404/405/422, a NUL in any text bound
for the database (``jobs.db.NulInText``, whatever route it came through) and,
as a last resort,
unexpected exceptions (500 ``internal_error``, logged with the traceback).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import OperationalError
from starlette.exceptions import HTTPException as StarletteHTTPException

from jobs.db import NulInText
from jobs.storage import StorageUnavailable
from pipeline.errors import InvalidInput

log = logging.getLogger(__name__)

#: HTTP status of each InvalidInput code raised at the door (docs/architecture.md)
INVALID_INPUT_STATUS: dict[str, int] = {"unsupported_format": 415}

_HTTP_CODES: dict[int, str] = {
    400: "bad_request", 401: "unauthorized", 403: "forbidden", 404: "not_found",
    405: "method_not_allowed", 406: "not_acceptable", 409: "conflict", 411: "length_required",
    413: "upload_too_large", 415: "unsupported_media_type", 422: "invalid_request",
    429: "too_many_requests", 503: "service_unavailable",
}


class ApiError(Exception):
    """An error answered to the client with a stable code."""

    def __init__(self, status: int, code: str, message: str,
                 details: list[dict[str, Any]] | None = None,
                 headers: dict[str, str] | None = None) -> None:
        super().__init__(message)
        self.status, self.code, self.message = status, code, message
        self.details, self.headers = details, headers


def error_body(code: str, message: str, details: list[Any] | None = None) -> dict[str, Any]:
    body: dict[str, Any] = {"code": code, "message": message}
    if details:
        body["details"] = details
    return {"error": body}


def error_response(status: int, code: str, message: str, details: list[Any] | None = None,
                   headers: Mapping[str, str] | None = None) -> JSONResponse:
    return JSONResponse(error_body(code, message, details), status_code=status, headers=headers)


def from_invalid_input(exc: InvalidInput, *, part: str | None = None) -> ApiError:
    message = f"{part}: {exc.message}" if part else exc.message
    return ApiError(INVALID_INPUT_STATUS.get(exc.code, 422), exc.code, message)


async def _api_error(_: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, ApiError)
    return error_response(exc.status, exc.code, exc.message, exc.details, exc.headers)


async def _invalid_input(_: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, InvalidInput)
    err = from_invalid_input(exc)
    return error_response(err.status, err.code, err.message)


async def _http_error(_: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StarletteHTTPException)
    code = _HTTP_CODES.get(exc.status_code, "http_error")
    message = exc.detail if isinstance(exc.detail, str) else code.replace("_", " ")
    return error_response(exc.status_code, code, message, headers=exc.headers)


async def _validation_error(_: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    details = [
        {"loc": [str(p) for p in err.get("loc", ())], "msg": err.get("msg", ""),
         "type": err.get("type", "")}
        for err in exc.errors()
    ]
    where = ", ".join(".".join(d["loc"]) for d in details)
    return error_response(422, "invalid_request", f"Invalid request: {where}.", details)


async def _database_down(request: Request, exc: Exception) -> JSONResponse:
    log.error("database unavailable on %s %s: %s", request.method, request.url.path, exc)
    return error_response(503, "database_unavailable", "The job ledger is unavailable; "
                          "try again later.", headers={"Retry-After": "5"})


async def _nul_in_text(request: Request, exc: Exception) -> JSONResponse:
    return error_response(422, "nul_in_text", "The request holds a NUL character in a text "
                          "(a query parameter, a header or a form field); remove it.")


async def _storage_down(request: Request, exc: Exception) -> JSONResponse:
    log.error("storage unavailable on %s %s: %s", request.method, request.url.path, exc)
    return error_response(503, "storage_unavailable", "The file store is unavailable; "
                          "try again later.", headers={"Retry-After": "5"})


async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    log.error("unhandled error on %s %s", request.method, request.url.path, exc_info=exc)
    return error_response(500, "internal_error", "Internal server error.")


def install_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(ApiError, _api_error)
    app.add_exception_handler(InvalidInput, _invalid_input)
    app.add_exception_handler(StarletteHTTPException, _http_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(OperationalError, _database_down)
    app.add_exception_handler(NulInText, _nul_in_text)
    app.add_exception_handler(StorageUnavailable, _storage_down)
    app.add_exception_handler(Exception, _unexpected)
