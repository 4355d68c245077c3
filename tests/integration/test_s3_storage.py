"""Two hosts that share no files: an API and a worker with different data folders,
PostgreSQL, Redis and an S3-protocol server (moto's standalone server, a real process
on loopback) as the only things in common.

The API stores the upload in the bucket, the worker reads it from there and publishes
the artifacts there, the API serves them (streamed, or as a presigned redirect), a
variant reads its parent's stored analysis from the bucket, and deleting the job
removes its objects.
"""

from __future__ import annotations

import hashlib
import uuid
from pathlib import Path

import httpx
import pytest

from tests.conftest import S3Server
from tests.integration.conftest import (
    TO2CAD,
    Service,
    Stack,
    free_port,
    service_env,
    wait_ready,
)
from tests.integration.flows import poll, submit
from tests.integration.samples import box_stl

pytestmark = pytest.mark.integration


def _job_files(folder: Path) -> list[Path]:
    """Files under ``folder`` that are a job's input or output (not logs, not the broker)."""
    names = {"model.stl", "model.step", "preview.glb", "report.json", "analysis.npz"}
    return [p for p in folder.rglob("*") if p.is_file() and p.name in names]


def test_api_and_worker_with_no_shared_files_complete_a_job_through_s3(
        make_stack, tmp_path: Path, postgres_url: str, redis_url: str,  # type: ignore[no-untyped-def]
        s3_server: S3Server) -> None:
    bucket = s3_server.new_bucket()
    common = dict(database_url=postgres_url, broker_url=redis_url,
                  queue_name=f"to2cad-test-{uuid.uuid4().hex[:8]}",
                  **s3_server.settings_env(bucket, prefix="to2cad"))
    api_dir, worker_dir = tmp_path / "api-host", tmp_path / "worker-host"
    stack: Stack = make_stack(service_env(data_dir=str(api_dir), **common), [*TO2CAD, "api"])
    stack.start_api()
    stack.start_worker(env=service_env(data_dir=str(worker_dir), **common))
    s3 = s3_server.client()
    with stack.client() as client:
        job = poll(client, submit(client, box_stl())["id"], timeout_s=240)
        assert job["status"] == "succeeded", (job, stack.logs())
        keys = {item["Key"] for item in
                s3.list_objects_v2(Bucket=bucket, Prefix=f"to2cad/{job['id']}/")["Contents"]}
        assert f"to2cad/{job['id']}/inputs/model.stl" in keys
        assert f"to2cad/{job['id']}/state/analysis.npz" in keys
        for artifact in job["artifacts"]:
            r = client.get(f"/v1/jobs/{job['id']}/artifacts/{artifact['name']}")
            assert r.status_code == 200, r.text
            assert r.headers["content-type"].startswith(artifact["media_type"])
            assert int(r.headers["content-length"]) == artifact["size"] == len(r.content)
            stored = s3.get_object(Bucket=bucket,
                                   Key=f"to2cad/{job['id']}/artifacts/{artifact['name']}")
            assert stored["Body"].read() == r.content
            assert hashlib.sha256(r.content).hexdigest() == artifact["sha256"]
        assert client.get(f"/v1/jobs/{job['id']}/artifacts/model.step").content.startswith(
            b"ISO-10303-21")

        # a variant on the worker host reads the parent's stored analysis from the bucket
        r = client.post(f"/v1/jobs/{job['id']}/variants",
                        json={"params": {"thickness_scale": 1.25}})
        assert r.status_code == 202, r.text
        variant = poll(client, r.json()["id"], timeout_s=240)
        assert variant["status"] == "succeeded", (variant, stack.logs())
        assert {a["name"] for a in variant["artifacts"]} >= {"model.step", "report.json"}

        # a second API process that answers downloads with presigned redirects
        presign_port = free_port()
        presigning = Service(
            "api-presign", [*TO2CAD, "api", "--host", "127.0.0.1", "--port", str(presign_port)],
            service_env(data_dir=str(tmp_path / "third-host"), s3_presign_downloads="true",
                        **common), tmp_path / "api-presign.log").start()
        try:
            base = f"http://127.0.0.1:{presign_port}"
            wait_ready(base, presigning, 60)
            r = httpx.get(f"{base}/v1/jobs/{job['id']}/artifacts/report.json", timeout=30)
            assert r.status_code == 307, r.text
            assert r.headers["location"].startswith(s3_server.endpoint_url)
            fetched = httpx.get(r.headers["location"], timeout=30)
            assert fetched.status_code == 200
            assert hashlib.sha256(fetched.content).hexdigest() == next(
                a["sha256"] for a in job["artifacts"] if a["name"] == "report.json")
        finally:
            presigning.stop()

        assert not _job_files(api_dir) and not _job_files(worker_dir)  # nothing local
        assert client.delete(f"/v1/jobs/{variant['id']}").status_code in (200, 204)
        assert client.delete(f"/v1/jobs/{job['id']}").status_code in (200, 204)
    left = s3.list_objects_v2(Bucket=bucket, Prefix=f"to2cad/{job['id']}/").get("Contents", [])
    assert left == []
