"""API behaviour in-process (real SQLite ledger, real filesystem broker, no worker).

End-to-end runs with live processes are in tests/integration; here the point
is the door: status codes, error bodies, and that a refused upload leaves
nothing behind.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.main import create_app
from jobs.settings import Settings
from tests.integration.samples import bad_inputs, box_stl

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return Settings(data_dir=tmp_path / "data", max_upload_mb=0.05, log_level="WARNING")


def _leftovers(settings: Settings) -> list[Path]:
    """Files a refused request must not leave: uploads, job folders, queued messages."""
    folders = (settings.upload_tmp_dir, settings.storage_dir, settings.broker_dir / "queue")
    return [p for folder in folders for p in folder.rglob("*") if p.is_file()]


def _assert_error(response, status: int, code: str) -> dict:  # type: ignore[no-untyped-def]
    assert response.status_code == status, response.text
    body = response.json()
    assert set(body) == {"error"} and body["error"]["code"] == code
    assert isinstance(body["error"]["message"], str) and body["error"]["message"]
    return body["error"]


def test_submit_returns_202_location_and_the_job(client: TestClient, settings: Settings) -> None:
    r = client.post("/v1/jobs", files={"file": ("box.stl", box_stl())},
                    data={"params": json.dumps({"strategy": "faceted", "target_faces": 500})})
    assert r.status_code == 202, r.text
    job = r.json()
    assert r.headers["location"].endswith(f"/v1/jobs/{job['id']}")
    for key in ("id", "status", "progress", "error", "artifacts", "params", "created_at",
                "started_at", "finished_at"):
        assert key in job
    assert job["status"] == "queued" and job["error"] is None and job["artifacts"] == []
    assert job["progress"] == {"stage": None, "step": None, "fraction": 0.0}
    assert job["params"]["strategy"] == "faceted" and job["params"]["target_faces"] == 500
    assert client.get(r.headers["location"]).json()["id"] == job["id"]
    assert len(list((settings.broker_dir / "queue").iterdir())) == 1  # really enqueued
    assert not list(settings.upload_tmp_dir.iterdir())


@pytest.mark.parametrize("case", sorted(bad_inputs()))
def test_bad_stl_is_refused_with_its_code_and_nothing_written(
        client: TestClient, settings: Settings, case: str) -> None:
    data, status, code = bad_inputs()[case]
    _assert_error(client.post("/v1/jobs", files={"file": ("part.stl", data)}), status, code)
    assert client.get("/v1/jobs").json()["total"] == 0
    assert _leftovers(settings) == []


@pytest.mark.parametrize("part", ["design_space", "non_design"])
def test_bad_auxiliary_mesh_is_refused(client: TestClient, settings: Settings, part: str) -> None:
    err = _assert_error(client.post("/v1/jobs", files={"file": ("a.stl", box_stl()),
                                                       part: ("b.stl", b"")}), 422, "empty_file")
    assert err["message"].startswith(part)
    assert _leftovers(settings) == []


@pytest.mark.parametrize("params, field", [('{"strategy": "best"}', "strategy"),
                                           ('{"target_faces": -3}', "target_faces"),
                                           ('{"nope": 1}', "nope"), ("{oops", None)])
def test_malformed_params(client: TestClient, settings: Settings, params: str,
                          field: str | None) -> None:
    err = _assert_error(client.post("/v1/jobs", files={"file": ("a.stl", box_stl())},
                                    data={"params": params}), 422, "invalid_params")
    assert err["details"]
    if field:
        assert [field] in [d["loc"] for d in err["details"]]
    assert _leftovers(settings) == []


def test_other_malformed_requests(client: TestClient, settings: Settings) -> None:
    _assert_error(client.post("/v1/jobs", files={"params": (None, "{}")}), 422, "missing_file")
    _assert_error(client.post("/v1/jobs", data={"x": "1"}), 415, "unsupported_media_type")
    _assert_error(client.post("/v1/jobs", files={"file": ("a.stl", box_stl()),
                                                 "extra": ("x", b"1")}), 422, "unexpected_part")
    _assert_error(client.post("/v1/jobs", files=[("file", ("a.stl", box_stl())),
                                                 ("file", ("b.stl", box_stl()))]),
                  422, "duplicate_part")
    _assert_error(client.post("/v1/jobs", files={"file": ("a.stl", box_stl()),
                                                 "load_case": ("l.json", b"[1")}),
                  422, "invalid_load_case")
    _assert_error(client.post("/v1/jobs", content=b"--xyz\r\nbroken",
                              headers={"content-type": "multipart/form-data; boundary=xyz"}),
                  422, "invalid_request")
    assert _leftovers(settings) == []


def test_upload_over_the_limit(client: TestClient, settings: Settings) -> None:
    big = box_stl() * 200  # ~137 kB > 0.05 MB
    _assert_error(client.post("/v1/jobs", files={"file": ("big.stl", big)}), 413,
                  "upload_too_large")

    def chunks() -> Iterator[bytes]:  # no Content-Length: counted while streaming
        yield b"--b\r\nContent-Disposition: form-data; name=\"file\"; filename=\"a.stl\"\r\n\r\n"
        for _ in range(100):
            yield b"\0" * 4096

    r = client.post("/v1/jobs", content=chunks(),
                    headers={"content-type": "multipart/form-data; boundary=b"})
    _assert_error(r, 413, "upload_too_large")
    assert _leftovers(settings) == []


def test_framework_errors_use_the_error_body(client: TestClient) -> None:
    _assert_error(client.get("/nowhere"), 404, "not_found")
    _assert_error(client.put("/healthz"), 405, "method_not_allowed")
    _assert_error(client.get("/v1/jobs?limit=0"), 422, "invalid_request")
    _assert_error(client.get("/v1/jobs?status=done"), 422, "invalid_request")
    _assert_error(client.get("/v1/jobs/not-a-job"), 404, "job_not_found")
    _assert_error(client.get("/v1/jobs/../../etc/passwd"), 404, "not_found")
    _assert_error(client.get("/v1/jobs/" + "a" * 32), 404, "job_not_found")
    _assert_error(client.delete("/v1/jobs/" + "a" * 32), 404, "job_not_found")
    _assert_error(client.get("/v1/jobs/" + "a" * 32 + "/events"), 404, "job_not_found")


def test_list_paginates_and_filters(client: TestClient) -> None:
    ids = [client.post("/v1/jobs", files={"file": ("a.stl", box_stl())}).json()["id"]
           for _ in range(3)]
    page = client.get("/v1/jobs?limit=2").json()
    assert page["total"] == 3 and len(page["items"]) == 2 and page["next_offset"] == 2
    last = client.get("/v1/jobs?limit=2&offset=2").json()
    assert last["next_offset"] is None
    assert {j["id"] for j in page["items"] + last["items"]} == set(ids)
    assert client.get("/v1/jobs?status=running").json()["total"] == 0
    assert client.get("/v1/jobs?status=queued").json()["total"] == 3


def test_delete_cancels_a_queued_job_then_deletes_it(client: TestClient,
                                                     settings: Settings) -> None:
    job = client.post("/v1/jobs", files={"file": ("a.stl", box_stl())}).json()
    r = client.delete(f"/v1/jobs/{job['id']}")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    assert r.json()["error"]["code"] == "cancelled"
    _assert_error(client.get(f"/v1/jobs/{job['id']}/artifacts/model.step"), 404,
                  "artifact_not_found")
    assert client.get(f"/v1/jobs/{job['id']}/artifacts").json() == []
    assert client.delete(f"/v1/jobs/{job['id']}").status_code == 204
    _assert_error(client.get(f"/v1/jobs/{job['id']}"), 404, "job_not_found")
    assert not (settings.storage_dir / job["id"]).exists()


def test_events_of_a_finished_job_end_immediately(client: TestClient) -> None:
    job = client.post("/v1/jobs", files={"file": ("a.stl", box_stl())}).json()
    client.delete(f"/v1/jobs/{job['id']}")
    with client.stream("GET", f"/v1/jobs/{job['id']}/events") as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        text = "".join(r.iter_text())
    assert "event: progress" in text and text.rstrip().endswith('"status":"cancelled"}')


def test_health_docs_and_page(client: TestClient) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}
    assert client.get("/readyz").json() == {"status": "ready", "database": "ok", "broker": "ok",
                                            "storage": "ok"}
    assert client.get("/docs").status_code == 200
    assert "/v1/jobs" in client.get("/openapi.json").json()["paths"]
    assert "to2cad" in client.get("/").text


def test_readyz_reports_an_unreachable_broker(tmp_path: Path) -> None:
    s = Settings(data_dir=tmp_path, broker_url="redis://127.0.0.1:1/0", log_level="ERROR")
    with TestClient(create_app(s)) as c:
        r = c.get("/readyz")
    err = _assert_error(r, 503, "not_ready")
    assert {"check": "database", "result": "ok"} in err["details"]


def test_app_does_not_import_geometry_kernels() -> None:
    import subprocess
    import sys

    code = ("import sys, app.main; bad = [m for m in sys.modules if m.split('.')[0] in "
            "('OCP', 'pymeshlab', 'gmsh', 'trimesh', 'worker') or m in ('pipeline.run',)]; "
            "print(bad)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_unreachable_broker_answers_503_and_keeps_nothing(tmp_path: Path) -> None:
    s = Settings(data_dir=tmp_path / "data", broker_url="redis://127.0.0.1:1/0",
                 log_level="CRITICAL")
    with TestClient(create_app(s)) as c:
        _assert_error(c.post("/v1/jobs", files={"file": ("a.stl", box_stl())}), 503,
                      "broker_unavailable")
        assert c.get("/v1/jobs").json()["total"] == 0
    assert _leftovers(s) == []


def test_stale_uploads_are_removed_at_start_up(tmp_path: Path) -> None:
    import os
    import time

    s = Settings(data_dir=tmp_path / "data", log_level="WARNING")
    s.ensure_directories()
    stale = s.upload_tmp_dir / ".upload-file-old.part"
    fresh = s.upload_tmp_dir / ".upload-file-new.part"
    stale.write_bytes(b"x")
    fresh.write_bytes(b"y")
    os.utime(stale, (time.time() - 7200, time.time() - 7200))
    with TestClient(create_app(s)):
        pass
    assert not stale.exists() and fresh.exists()


def test_optional_parts_are_stored_with_the_job(client: TestClient, settings: Settings) -> None:
    r = client.post("/v1/jobs", files={
        "file": ("part.stl", box_stl()), "design_space": ("ds.stl", box_stl()),
        "non_design": ("nd.stl", box_stl()),
        "load_case": ("lc.json", b'{"loads": [{"force_n": [0, 0, -100]}]}')})
    assert r.status_code == 202, r.text
    inputs = settings.storage_dir / r.json()["id"] / "inputs"
    assert sorted(p.name for p in inputs.iterdir()) == [
        "design_space.stl", "load_case.json", "model.stl", "non_design.stl"]
    assert (inputs / "model.stl").read_bytes() == box_stl()
    assert not list(settings.upload_tmp_dir.iterdir())


def test_the_job_names_every_uploaded_file_by_role(client: TestClient) -> None:
    r = client.post("/v1/jobs", files={
        "file": ("bracket v2.stl", box_stl(), "model/stl"),
        "design_space": ("space.stl", box_stl(), "model/stl"),
        "load_case": ("case 1.json", b'{"name": "x"}', "application/json")})
    assert r.status_code == 202, r.text
    files = r.json()["input_files"]
    assert set(files) == {"model", "design_space", "load_case"}
    assert files["design_space"] == "space.stl" and files["model"].endswith(".stl")
    assert "/" not in "".join(files.values())
    again = client.get(f"/v1/jobs/{r.json()['id']}").json()
    assert again["input_files"] == files


def test_status_has_an_etag_and_answers_304_while_the_job_is_unchanged(
        client: TestClient) -> None:
    job = client.post("/v1/jobs", files={"file": ("box.stl", box_stl())}).json()
    first = client.get(f"/v1/jobs/{job['id']}")
    assert first.status_code == 200 and first.json() == job
    etag = first.headers["etag"]
    assert etag.startswith('"') and first.headers["cache-control"] == "no-cache"
    same = client.get(f"/v1/jobs/{job['id']}", headers={"If-None-Match": etag})
    assert same.status_code == 304 and same.content == b"" and same.headers["etag"] == etag
    client.app.state.runtime.ledger.start_attempt(job["id"], worker="w:1")  # type: ignore[attr-defined]
    changed = client.get(f"/v1/jobs/{job['id']}", headers={"If-None-Match": etag})
    assert changed.status_code == 200 and changed.json()["status"] == "running"
    assert changed.headers["etag"] != etag
    missing = client.get("/v1/jobs/" + "0" * 32, headers={"If-None-Match": etag})
    assert missing.status_code == 404 and missing.json()["error"]["code"] == "job_not_found"
