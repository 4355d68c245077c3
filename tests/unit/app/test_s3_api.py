"""The API on S3 storage (a real S3-protocol server process): uploads land in the
bucket, downloads stream from it, and an unreachable store is a 503 with a code."""

from __future__ import annotations

from pathlib import Path

from fastapi.testclient import TestClient

from app.main import create_app
from jobs.settings import Settings
from tests.conftest import S3Server
from tests.integration.samples import box_stl


def _error(response, status: int, code: str) -> dict:  # type: ignore[no-untyped-def]
    assert response.status_code == status, response.text
    body = response.json()
    assert set(body) == {"error"} and body["error"]["code"] == code
    return body["error"]  # type: ignore[no-any-return]


def test_an_upload_is_stored_in_the_bucket_and_nothing_locally(
        s3_server: S3Server, tmp_path: Path) -> None:
    bucket = s3_server.new_bucket()
    settings = Settings(data_dir=tmp_path / "data", log_level="WARNING",
                        **s3_server.settings_env(bucket))  # type: ignore[arg-type]
    with TestClient(create_app(settings)) as client:
        assert client.get("/readyz").json()["storage"] == "ok"
        r = client.post("/v1/jobs", files={"file": ("part.stl", box_stl(), "model/stl")})
        assert r.status_code == 202, r.text
        job_id = r.json()["id"]
    stored = s3_server.client().get_object(Bucket=bucket, Key=f"jobs/{job_id}/inputs/model.stl")
    assert stored["Body"].read() == box_stl()
    assert not (tmp_path / "data" / "jobs").exists()
    assert [p for p in (tmp_path / "data" / "tmp").rglob("*") if p.is_file()] == []


def test_an_unreachable_store_answers_503_and_keeps_no_job(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path / "data", log_level="CRITICAL",
                        storage_url="s3://to2cad-absent/jobs", s3_max_attempts=1,
                        s3_endpoint_url="http://127.0.0.1:9", s3_access_key_id="k",
                        s3_secret_access_key="s")
    with TestClient(create_app(settings)) as client:
        err = _error(client.get("/readyz"), 503, "not_ready")
        assert {"check": "database", "result": "ok"} in err["details"]
        assert any(d["check"] == "storage" and d["result"] != "ok" for d in err["details"])
        r = client.post("/v1/jobs", files={"file": ("part.stl", box_stl(), "model/stl")})
        _error(r, 503, "storage_unavailable")
        assert r.headers["retry-after"] == "5"
        assert client.get("/v1/jobs").json()["items"] == []
    assert [p for p in (tmp_path / "data" / "tmp").rglob("*") if p.is_file()] == []
