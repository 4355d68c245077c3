"""Hostile requests against a live ``to2cad api``, embedded (SQLite) and distributed
(PostgreSQL + Redis): what the fuzzers found (issue 17, F1-F4) is a 4xx with the JSON
error body and a stable code, on a connection the server keeps open.

F1 integers of 5,000 digits and F2 JSON nested 100,000 deep, in ``params``, in
``load_case`` and in a variant's body; F3 a multipart boundary of 300 characters;
F4 NUL in a query parameter and in ``callback_url`` (a psycopg ``DataError`` on
PostgreSQL before). Each probe goes out on one raw keep-alive connection, which
must then still answer ``GET /healthz``.
"""

from __future__ import annotations

import json
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.integration.conftest import TO2CAD, Service, free_port, service_env, wait_ready
from tests.integration.hardening import WEBHOOK_SECRET
from tests.integration.rawhttp import RawConnection, http_request, multipart
from tests.integration.samples import box_stl

pytestmark = pytest.mark.integration

BIG_INT = "9" * 5000
#: the active-job limit of the live APIs (the last test submits 3 x this at once)
LIMIT = 3
DEEP = "[" * 100_000


class LiveApi:
    def __init__(self, base_url: str, port: int, database_url: str) -> None:
        self.base_url, self.port, self.database_url = base_url, port, database_url

    def connection(self) -> RawConnection:
        return RawConnection("127.0.0.1", self.port)


def _start(folder: Path, **env: str) -> tuple[Service, int]:
    port = free_port()
    service = Service("api", [*TO2CAD, "api", "--host", "127.0.0.1", "--port", str(port)],
                      service_env(data_dir=str(folder / "data"), webhook_secret=WEBHOOK_SECRET,
                                  webhook_allow_private="1", rate_limit_requests="0",
                                  max_upload_mb="2", max_active_jobs_per_tenant=str(LIMIT),
                                  **env), folder / "api.log").start()
    wait_ready(f"http://127.0.0.1:{port}", service, 60)
    return service, port


@pytest.fixture(scope="module", params=["embedded", "distributed"])
def live(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
         ) -> Iterator[LiveApi]:
    folder = tmp_path_factory.mktemp(f"hostile-{request.param}")
    if request.param == "embedded":
        service, port = _start(folder)
        database_url = f"sqlite:///{folder / 'data' / 'to2cad.sqlite3'}"
        try:
            yield LiveApi(f"http://127.0.0.1:{port}", port, database_url)
        finally:
            service.stop()
        return
    import psycopg

    admin = request.getfixturevalue("postgres_admin_url")
    redis_url = request.getfixturevalue("redis_url")
    name = f"to2cad_hostile_{uuid.uuid4().hex[:10]}"
    with psycopg.connect(admin, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    database_url = f"{admin.rsplit('/', 1)[0]}/{name}"
    service, port = _start(folder, database_url=database_url, broker_url=redis_url,
                           queue_name=f"to2cad-test-{uuid.uuid4().hex[:8]}")
    try:
        yield LiveApi(f"http://127.0.0.1:{port}", port, database_url)
    finally:
        service.stop()
        with psycopg.connect(admin, autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def _submit(**parts: tuple[str | None, bytes]) -> bytes:
    body, content_type = multipart([("file", "box.stl", box_stl())]
                                   + [(name, fn, data) for name, (fn, data) in parts.items()])
    return http_request("POST", "/v1/jobs", body=body, headers={"Content-Type": content_type})


def _variant(parent_id: str, body: bytes) -> bytes:
    return http_request("POST", f"/v1/jobs/{parent_id}/variants", body=body,
                        headers={"Content-Type": "application/json"})


def _succeeded_parent(live: LiveApi) -> str:
    """A job the API accepted, marked succeeded in the ledger as a worker would."""
    from jobs.db import make_engine
    from jobs.ledger import Ledger
    from jobs.states import JobStatus

    with live.connection() as conn:
        response = conn.request(_submit())
    assert response.status == 202, response.body
    job_id = str(response.json()["id"])
    engine = make_engine(live.database_url)
    try:
        ledger = Ledger(engine)
        ledger.start_attempt(job_id, worker="test:1")
        ledger.finish(job_id, JobStatus.SUCCEEDED)
    finally:
        engine.dispose()
    return job_id


def _probes(parent_id: str) -> list[tuple[str, bytes, int, str]]:
    """(label, request bytes, status, error code) of every F1-F4 probe."""
    huge_boundary = "b" * 300
    body, _ = multipart([("file", "box.stl", box_stl())], boundary=huge_boundary)
    return [
        ("F1 params", _submit(params=(None, f'{{"target_faces": {BIG_INT}}}'.encode())),
         422, "invalid_params"),
        ("F2 params", _submit(params=(None, DEEP.encode())), 422, "invalid_params"),
        ("F1 load_case", _submit(load_case=("lc.json", f'{{"n": {BIG_INT}}}'.encode())),
         422, "invalid_load_case"),
        ("F2 load_case", _submit(load_case=("lc.json", ('{"a":' * 50_000).encode())),
         422, "invalid_load_case"),
        ("F1 variant", _variant(parent_id, f'{{"params": {{"fea_order": {BIG_INT}}}}}'.encode()),
         422, "invalid_params"),
        ("F2 variant", _variant(parent_id, b"[" * 60_000), 422, "invalid_params"),
        ("F2 variant, over the body limit", _variant(parent_id, DEEP.encode()),
         413, "body_too_large"),
        ("F3 boundary", http_request("POST", "/v1/jobs", body=body, headers={
            "Content-Type": f"multipart/form-data; boundary={huge_boundary}"}),
         422, "invalid_request"),
        ("F4 parent_id", http_request("GET", "/v1/jobs?parent_id=%00"), 422, "nul_in_text"),
        ("F4 parent_id inside", http_request("GET", f"/v1/jobs?parent_id={parent_id[:8]}%00x"),
         422, "nul_in_text"),
        ("F4 status", http_request("GET", "/v1/jobs?status=%00"), 422, "invalid_request"),
        ("F4 callback_url", _submit(callback_url=(None, b"http://127.0.0.1:9/\0hook")),
         422, "invalid_callback_url"),
        ("F4 variant callback_url", _variant(parent_id, json.dumps(
            {"callback_url": "http://127.0.0.1:9/\u0000"}).encode()),
         422, "invalid_callback_url"),
        ("F4 job id", http_request("GET", "/v1/jobs/%00"), 404, "job_not_found"),
    ]


def test_hostile_requests_are_4xx_json_and_the_connection_is_kept(live: LiveApi) -> None:
    parent_id = _succeeded_parent(live)
    failures = []
    with live.connection() as conn:
        port = conn.sock.getsockname()[1]
        for label, data, status, code in _probes(parent_id):
            response = conn.request(data)
            if (response.status, response.error_code) != (status, code):
                failures.append((label, response.status, response.body[:200]))
            if status == 413:  # the server closes after refusing an oversized body
                assert response.headers.get("connection") == "close", label
                conn.close()
                conn = live.connection()
                port = conn.sock.getsockname()[1]
                continue
            assert response.headers.get("connection") != "close", label
            health = conn.request(http_request("GET", "/healthz"))
            assert health.status == 200, (label, health.body)
            assert conn.sock.getsockname()[1] == port  # the same connection throughout
    assert not failures, failures
    with live.connection() as conn:  # nothing refused became a job (the parent only)
        listing = conn.request(http_request("GET", "/v1/jobs")).json()
    assert listing["total"] == 1, listing


def test_simultaneous_submissions_pass_the_active_job_limit_exactly(live: LiveApi) -> None:
    """3 x LIMIT submissions of one tenant at once (no worker: jobs stay queued) create
    exactly LIMIT jobs; the others are 429 too_many_active_jobs (the count before the
    insert let one more through)."""
    import threading

    before = _count_active(live)
    assert before == 0
    barrier = threading.Barrier(3 * LIMIT)
    answers: list[tuple[int, str | None]] = []

    def submit() -> None:
        with live.connection() as conn:
            data = _submit()
            barrier.wait()
            response = conn.request(data)
            answers.append((response.status, response.error_code))

    threads = [threading.Thread(target=submit) for _ in range(3 * LIMIT)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=120)
    assert sorted(answers, key=str) == sorted([(202, None)] * LIMIT + [
        (429, "too_many_active_jobs")] * (2 * LIMIT), key=str), answers
    assert _count_active(live) == LIMIT


def _count_active(live: LiveApi) -> int:
    with live.connection() as conn:
        listing = conn.request(http_request("GET", "/v1/jobs?status=queued")).json()
    return int(listing["total"])


_HOST = b"Host: 127.0.0.1\r\n"
_UPLOAD = _HOST + b"Content-Type: multipart/form-data; boundary=b\r\n"
#: issue 17, F10: requests the HTTP parser itself refuses, before or while the app reads
MALFORMED = {
    "Content-Length not a number": b"POST /v1/jobs HTTP/1.1\r\n" + _UPLOAD
    + b"Content-Length: abc\r\n\r\n",
    "negative Content-Length": b"POST /v1/jobs HTTP/1.1\r\n" + _UPLOAD
    + b"Content-Length: -5\r\n\r\n",
    "two different Content-Lengths": b"POST /v1/jobs HTTP/1.1\r\n" + _UPLOAD
    + b"Content-Length: 5\r\nContent-Length: 7\r\n\r\nhello",
    "chunk size not hex": b"POST /v1/jobs HTTP/1.1\r\n" + _UPLOAD
    + b"Transfer-Encoding: chunked\r\n\r\nzz\r\nhello\r\n0\r\n\r\n",
    "chunked broken after a chunk (the app reading)": b"POST /v1/jobs HTTP/1.1\r\n" + _UPLOAD
    + b"Transfer-Encoding: chunked\r\n\r\n5\r\n--b\r\n\r\nxyz\r\n",
    "non-UTF-8 request line": b"GET /v1/jobs/\xff\xfe HTTP/1.1\r\n" + _HOST + b"\r\n",
    "NUL in a header": b"GET /v1/jobs HTTP/1.1\r\n" + _HOST + b"X-API-Key: a\x00b\r\n\r\n",
    "NUL in the request line": b"GET /v1/jobs\x00 HTTP/1.1\r\n" + _HOST + b"\r\n",
    "not HTTP at all (TLS hello)": b"\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03\r\n\r\n",
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_http_is_a_json_400_then_the_connection_closes(live: LiveApi,
                                                                 case: str) -> None:
    with live.connection() as conn:
        response = conn.request(MALFORMED[case])
        assert response.status == 400, (case, response.body)
        assert response.headers["content-type"] == "application/json"
        assert response.error_code == "malformed_http" and response.json()["error"]["message"]
        assert response.headers["connection"] == "close"
        assert conn.is_closed_by_server()  # the framing is lost: nothing after it is read
    with live.connection() as conn:  # and the server serves the next connection
        assert conn.request(http_request("GET", "/healthz")).status == 200
