"""The status poll's fast path (app/fastpath.py): ``GET /v1/jobs/{id}`` is answered
before FastAPI's middleware and router, and every answer — 200, 304, each error — is the
one the route gives (checked against the same app called as plain FastAPI); a key is
counted once per poll."""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from fastapi import FastAPI
from starlette.middleware import Middleware
from starlette.types import ASGIApp, Receive, Scope, Send

from app.main import create_app
from jobs.db import make_engine
from jobs.keys import KeyStore
from jobs.settings import Settings
from tests.integration.samples import box_stl

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient


class _Seen:
    """Innermost middleware: the paths that reached the router."""

    paths: list[str] = []

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            _Seen.paths.append(scope["path"])
        await self.app(scope, receive, send)


@contextmanager
def _client(settings: Settings, *, fast: bool) -> Iterator[TestClient]:
    app = create_app(settings)
    app.user_middleware.append(Middleware(_Seen))

    async def framework_only(scope: Scope, receive: Receive, send: Send) -> None:
        await FastAPI.__call__(app, scope, receive, send)

    with TestClient(app if fast else framework_only) as client:
        yield client


def _answer(response) -> tuple[int, bytes, dict[str, str]]:  # type: ignore[no-untyped-def]
    headers = {k: v for k, v in response.headers.items() if k != "date"}
    return response.status_code, response.content, headers


def _polls(client: TestClient, job_id: str, key: str, etag: str) -> list[tuple]:
    auth = {"X-API-Key": key}
    requests = [
        (f"/v1/jobs/{job_id}", auth),
        (f"/v1/jobs/{job_id}", {**auth, "If-None-Match": etag}),
        (f"/v1/jobs/{job_id}", {**auth, "If-None-Match": '"other"'}),
        (f"/v1/jobs/{job_id}?verbose=1", auth),
        ("/v1/jobs/" + "0" * 32, auth),
        ("/v1/jobs/bad%00id", auth),
        (f"/v1/jobs/{job_id}", {}),
        (f"/v1/jobs/{job_id}", {"Authorization": "Basic abc"}),
        (f"/v1/jobs/{job_id}", {"X-API-Key": "no-such-key"}),
    ]
    return [_answer(client.get(path, headers=headers)) for path, headers in requests]


def test_every_status_answer_is_the_routes_and_skips_the_router(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path / "data", log_level="WARNING")
    answers = {}
    for fast in (False, True):
        with _client(settings, fast=fast) as client:
            if not fast:  # the app has migrated the ledger: a key, a job and its ETag
                _, key = KeyStore(make_engine(settings.effective_database_url)).create("acme")
                job = client.post("/v1/jobs", files={"file": ("box.stl", box_stl())},
                                  headers={"X-API-Key": key}).json()
                etag = client.get(f"/v1/jobs/{job['id']}",
                                  headers={"X-API-Key": key}).headers["etag"]
            _Seen.paths = []
            answers[fast] = _polls(client, job["id"], key, etag)
            reached = list(_Seen.paths)
        assert (reached == []) if fast else len(reached) == len(answers[fast]), reached
    assert answers[True] == answers[False]
    statuses = [status for status, _, _ in answers[True]]
    assert statuses == [200, 304, 200, 200, 404, 404, 401, 401, 401]


def test_a_poll_counts_once_against_the_rate_limit(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path / "data", log_level="WARNING",
                        rate_limit_requests=4, rate_limit_window_s=60)
    with _client(settings, fast=True) as client:
        _, key = KeyStore(make_engine(settings.effective_database_url)).create("acme")
        job = client.post("/v1/jobs", files={"file": ("box.stl", box_stl())},
                          headers={"X-API-Key": key}).json()  # 1 of 4
        codes = [client.get(f"/v1/jobs/{job['id']}", headers={"X-API-Key": key}).status_code
                 for _ in range(4)]
        assert codes == [200, 200, 200, 429]
        limited = client.get(f"/v1/jobs/{job['id']}", headers={"X-API-Key": key})
        assert limited.json()["error"]["code"] == "rate_limited"
        assert 1 <= int(limited.headers["retry-after"]) <= 60
