"""The status poll without the framework: ``GET /v1/jobs/{id}`` answered in front of
FastAPI's router.

Polling the job JSON is most of an API's requests (a TO solver polls every job once a
second). Through FastAPI's routing, dependency resolution, response classes and
exception middleware, its framework part cost more than the key check, the row and the
JSON together (callgrind, docs/benchmarks.md). :func:`answer_status_poll`, called
by the app before FastAPI sees the request (:class:`app.main.To2cadApi`), answers
exactly that request itself — the same body, ``ETag``, ``Cache-Control`` and
``If-None-Match`` → 304 as the route in :mod:`app.routers.jobs`, and the same error
bodies, by passing what it raises to the app's own exception handlers; every other
request goes to FastAPI unchanged. The route stays for the OpenAPI document and for
requests the fast path does not take (HEAD, a ``root_path``).
"""

from __future__ import annotations

import hashlib
from typing import Any

import anyio.to_thread
from starlette.requests import Request
from starlette.types import Receive, Scope, Send

from app.auth import identify, presented_key
from app.deps import load_job
from app.schemas import job_out

__all__ = ["answer_status_poll", "job_body", "not_modified", "status_headers"]

_PREFIX = "/v1/jobs/"


def job_body(request: Request, key: str | None, job_id: str) -> bytes:
    """The job JSON of ``job_id`` for the caller of ``key`` (checked and counted against
    its rate limit), serialised; blocking (database), run in a worker thread."""
    state = request.app.state
    runtime = state.runtime
    engine = runtime.ledger.engine
    # one pool checkout for key, rate count and job; on PostgreSQL in autocommit, so that
    # single statements need no BEGIN/COMMIT round trips (the count is one atomic upsert;
    # on SQLite the switch itself costs more than it saves)
    with engine.connect() as connection:
        if engine.dialect.name == "postgresql":
            connection = connection.execution_options(isolation_level="AUTOCOMMIT")
        caller = identify(runtime.settings, state.keys, state.limiter, key,
                          connection=connection)
        job = load_job(runtime, job_id, caller.tenant, connection=connection)
    return job_out(request, job).model_dump_json().encode()


def status_headers(body: bytes) -> dict[str, str]:
    """The ``ETag`` and ``Cache-Control`` of a job JSON ``body``."""
    return {"ETag": f'"{hashlib.sha256(body).hexdigest()[:32]}"', "Cache-Control": "no-cache"}


def not_modified(etag: str, if_none_match: str | None) -> bool:
    """True if ``If-None-Match`` names ``etag`` (or is ``*``)."""
    if not if_none_match:
        return False
    return if_none_match.strip() == "*" or etag in if_none_match


async def answer_status_poll(app: Any, scope: Scope, receive: Receive, send: Send) -> bool:
    """Answer ``scope`` if it is a status poll (True), else leave it (False). ``app``: the
    FastAPI app whose state, settings and exception handlers the answer uses."""
    if not _is_status_poll(scope):
        return False
    scope["app"] = app
    request = Request(scope, receive)
    try:
        await _answer(request, send)
    except Exception as exc:  # noqa: BLE001 - answered by the app's own handlers
        response = await _handled(request, exc)
        await response(scope, receive, send)
    return True


def _is_status_poll(scope: Scope) -> bool:
    if scope["type"] != "http" or scope["method"] != "GET" or scope.get("root_path"):
        return False
    path: str = scope["path"]
    return (path.startswith(_PREFIX) and len(path) > len(_PREFIX)
            and "/" not in path[len(_PREFIX):])


async def _answer(request: Request, send: Send) -> None:
    job_id = request.scope["path"][len(_PREFIX):]
    body = await anyio.to_thread.run_sync(job_body, request, presented_key(request), job_id)
    headers = status_headers(body)
    if not_modified(headers["ETag"], request.headers.get("if-none-match")):
        status, body = 304, b""
        raw = []
    else:
        status = 200
        raw = [(b"content-type", b"application/json"),
               (b"content-length", str(len(body)).encode())]
    raw += [(name.lower().encode(), value.encode()) for name, value in headers.items()]
    await send({"type": "http.response.start", "status": status, "headers": raw})
    await send({"type": "http.response.body", "body": body})


async def _handled(request: Request, exc: Exception) -> Any:
    """What the app's exception handlers answer to ``exc`` (the most specific class
    registered; ``Exception``'s handler is the app's 500)."""
    handlers = request.app.exception_handlers
    for cls in type(exc).__mro__:
        handler = handlers.get(cls)
        if handler is not None:
            return await handler(request, exc)
    raise exc
